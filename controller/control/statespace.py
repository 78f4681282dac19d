"""Discrete single-input single-output state-space filters, run once per control tick.

The matrices are fixed when the filter is built (read-only numpy arrays, for analysis); `step()` runs
on plain Python floats because for the orders used here (up to about 8 states) that is several times
faster than numpy's per-call overhead. Only numpy and scipy.signal are needed at run time: the
H-infinity synthesis (python-control, slycot) happens at design time, see `hinf.py`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy import linalg, signal

from controller.errors import ConfigurationError

#: Discretisation methods accepted by the constructors (scipy.signal.cont2discrete names, "tustin"
#: being an alias of "bilinear").
DiscretisationMethod = Literal["tustin", "bilinear", "zoh", "foh", "euler", "backward_diff"]

FloatArray = npt.NDArray[np.float64]

#: True when this module runs compiled (controller/compiled.py): there the plain loops of `step` are
#: native code, and a call out to the generated Python `step` (and its attribute access into a
#: native object) costs several times the arithmetic; interpreted, the generated code is the faster.
_NATIVE = not __file__.endswith(".py")


def _as_matrix(name: str, value: npt.ArrayLike, shape: tuple[int, int]) -> FloatArray:
    arr = np.array(value, dtype=np.float64, copy=True)
    if arr.ndim == 0 and shape == (1, 1):
        arr = arr.reshape(1, 1)
    if arr.shape != shape:
        raise ConfigurationError(f"{name}: shape {arr.shape} but {shape} expected")
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"{name}: contains non-finite values")
    arr.setflags(write=False)
    return arr


class DiscreteStateSpace:
    """x[k+1] = A x[k] + B u[k];  y[k] = C x[k] + D u[k]  (SISO, sample time `dt_s`).

    The matrices are immutable; the state is the only thing that changes.
    """

    __slots__ = (
        "_A", "_B", "_C", "_D", "_a", "_b", "_bumpless_target", "_bumpless_u", "_c", "_d", "_dc_gain",
        "_n", "_step", "_x", "dt_s",
    )  # fmt: skip

    def __init__(
        self,
        A: npt.ArrayLike,
        B: npt.ArrayLike,
        C: npt.ArrayLike,
        D: npt.ArrayLike,
        dt_s: float,
    ) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ConfigurationError(f"dt_s={dt_s}: sample time must be finite and > 0")
        a = np.atleast_2d(np.asarray(A, dtype=np.float64))
        n = a.shape[0] if a.size else 0
        self._A = _as_matrix("A", a if n else np.zeros((0, 0)), (n, n))
        self._B = _as_matrix(
            "B", np.asarray(B, dtype=np.float64).reshape(n, -1) if n else np.zeros((0, 1)), (n, 1)
        )
        self._C = _as_matrix(
            "C", np.asarray(C, dtype=np.float64).reshape(-1, n) if n else np.zeros((1, 0)), (1, n)
        )
        self._D = _as_matrix("D", np.asarray(D, dtype=np.float64).reshape(1, 1), (1, 1))
        self.dt_s = float(dt_s)
        self._n = n
        # Plain floats for the hot path.
        self._a: list[list[float]] = [[float(v) for v in row] for row in self._A]
        self._b: list[float] = [float(v) for v in self._B[:, 0]]
        self._c: list[float] = [float(v) for v in self._C[0, :]]
        self._d: float = float(self._D[0, 0])
        self._x: list[float] = [0.0] * n
        self._step = _compile_step(self._a, self._b, self._c, self._d)
        # initialise_bumpless runs on the loop thread (a controller switch, an enable, a clamped
        # set-point): its least-squares solution is linear in (u0, target), so it is solved once here.
        self._bumpless_u, self._bumpless_target = _bumpless_gains(self._A, self._B, self._C)
        self._dc_gain = self._compute_dc_gain()

    # -- construction -------------------------------------------------------------------------------

    @classmethod
    def from_continuous_ss(
        cls,
        A: npt.ArrayLike,
        B: npt.ArrayLike,
        C: npt.ArrayLike,
        D: npt.ArrayLike,
        dt_s: float,
        method: DiscretisationMethod = "tustin",
    ) -> DiscreteStateSpace:
        """Discretise a continuous SISO realisation with scipy.signal.cont2discrete."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ConfigurationError(f"dt_s={dt_s}: sample time must be finite and > 0")
        scipy_method = "bilinear" if method == "tustin" else method
        a = np.atleast_2d(np.asarray(A, dtype=np.float64))
        n = a.shape[0]
        b = np.asarray(B, dtype=np.float64).reshape(n, 1)
        c = np.asarray(C, dtype=np.float64).reshape(1, n)
        d = np.asarray(D, dtype=np.float64).reshape(1, 1)
        for name, m in (("A", a), ("B", b), ("C", c), ("D", d)):
            if not np.all(np.isfinite(m)):
                raise ConfigurationError(f"{name}: contains non-finite values")
        ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), dt_s, method=scipy_method)
        return cls(ad, bd, cd, dd, dt_s)

    @classmethod
    def from_continuous_tf(
        cls,
        num: Sequence[float] | npt.ArrayLike,
        den: Sequence[float] | npt.ArrayLike,
        dt_s: float,
        method: DiscretisationMethod = "tustin",
    ) -> DiscreteStateSpace:
        """Discretise a proper continuous transfer function num(s)/den(s) (highest power first)."""
        num_a = np.atleast_1d(np.asarray(num, dtype=np.float64))
        den_a = np.atleast_1d(np.asarray(den, dtype=np.float64))
        if not (np.all(np.isfinite(num_a)) and np.all(np.isfinite(den_a))):
            raise ConfigurationError("transfer function: non-finite coefficient")
        den_a = np.trim_zeros(den_a, "f")
        num_a = np.trim_zeros(num_a, "f")
        if den_a.size == 0:
            raise ConfigurationError("transfer function: denominator is zero")
        if num_a.size > den_a.size:
            raise ConfigurationError(
                f"transfer function: improper (numerator degree {num_a.size - 1} > "
                f"denominator degree {den_a.size - 1})"
            )
        if num_a.size == 0:
            num_a = np.zeros(1)
        if den_a.size == 1:  # static gain
            return cls(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), num_a[-1:] / den_a[0], dt_s)
        a, b, c, d = signal.tf2ss(num_a, den_a)
        # Balancing keeps large coefficients (e.g. 1e8 in the published K) well conditioned.
        t = _balancing_transform(a)
        ti = np.linalg.inv(t)
        return cls.from_continuous_ss(ti @ a @ t, ti @ b, c @ t, d, dt_s, method)

    @classmethod
    def gain(cls, k: float, dt_s: float) -> DiscreteStateSpace:
        """A static gain (no state)."""
        return cls(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[k]], dt_s)

    # -- matrices (read-only) -------------------------------------------------------------------------

    @property
    def A(self) -> FloatArray:
        return self._A

    @property
    def B(self) -> FloatArray:
        return self._B

    @property
    def C(self) -> FloatArray:
        return self._C

    @property
    def D(self) -> FloatArray:
        return self._D

    @property
    def order(self) -> int:
        return self._n

    @property
    def state(self) -> tuple[float, ...]:
        return tuple(self._x)

    # -- run time ------------------------------------------------------------------------------------

    def step(self, u: float) -> float:
        """Output for input u at this sample, then advance the state by one sample."""
        if not _NATIVE:
            return self._step(self, u)
        # The generated step's sums in the same order (y = D u + C_0 x_0 + ..., x'_i = B_i u +
        # A_i0 x_0 + ...): bit for bit its result (tests/controller/test_compiled.py).
        x = self._x
        c = self._c
        y = self._d * u
        for j in range(self._n):
            y += c[j] * x[j]
        b = self._b
        nxt: list[float] = []
        for i, row in enumerate(self._a):
            s = b[i] * u
            for j in range(self._n):
                s += row[j] * x[j]
            nxt.append(s)
        self._x = nxt
        return y

    def output(self, u: float) -> float:
        """Output for input u without advancing the state."""
        y = self._d * u
        for ci, xi in zip(self._c, self._x, strict=True):
            y += ci * xi
        return y

    def reset(self, state: Sequence[float] | None = None) -> None:
        """Zero the state, or set it to `state`."""
        if state is None:
            self._x = [0.0] * self._n
            return
        if len(state) != self._n:
            raise ConfigurationError(f"state: length {len(state)} but the order is {self._n}")
        values = [float(v) for v in state]
        if not all(math.isfinite(v) for v in values):
            raise ConfigurationError("state: contains non-finite values")
        self._x = values

    def dc_gain(self) -> float:
        """y/u at steady state, C (I - A)^-1 B + D; inf when the filter integrates."""
        return self._dc_gain

    def _compute_dc_gain(self) -> float:
        if self._n == 0:
            return self._d
        m = np.eye(self._n) - self._A
        if abs(np.linalg.det(m)) < 1e-14 * max(1.0, float(np.abs(m).max()) ** self._n):
            return math.inf
        return float((self._C @ np.linalg.solve(m, self._B))[0, 0] + self._d)

    def initialise_bumpless(self, u0: float, y0: float) -> None:
        """Set the state so that the output is exactly y0 for input u0 and the state is as close to
        steady (x = A x + B u0) as that allows.

        Used when switching controllers: the new controller starts from the command the old one
        was giving, so the motor velocity set-point does not jump. With an integrator in the filter
        the state is steady and the output stays at y0; without one the output decays from y0
        towards the filter's own steady value, smoothly.
        """
        if not (math.isfinite(u0) and math.isfinite(y0)):
            raise ConfigurationError(f"bumpless initialisation: non-finite u0={u0} or y0={y0}")
        n = self._n
        if n == 0:
            return
        target = y0 - self._d * u0
        self._x = [
            gu * u0 + gt * target for gu, gt in zip(self._bumpless_u, self._bumpless_target, strict=True)
        ]

    def frequency_response(self, freqs_hz: npt.ArrayLike) -> npt.NDArray[np.complex128]:
        """H(e^{jωT}) at the given frequencies (analysis only)."""
        f = np.atleast_1d(np.asarray(freqs_hz, dtype=np.float64))
        z = np.exp(1j * 2.0 * np.pi * f * self.dt_s)
        out = np.empty(f.shape, dtype=np.complex128)
        eye = np.eye(self._n)
        for k, zk in enumerate(z):
            if self._n:
                out[k] = (self._C @ np.linalg.solve(zk * eye - self._A, self._B))[0, 0] + self._d
            else:
                out[k] = self._d
        return out


def _bumpless_gains(a: FloatArray, b: FloatArray, c: FloatArray) -> tuple[list[float], list[float]]:
    """x = g_u u0 + g_t target: the state of `initialise_bumpless`, as two vectors.

    With C = 0 the state is the steady one, x = (I - A)^+ B u0. Otherwise the state minimises
    ||(I - A) x - B u0||^2 subject to C x = target (KKT system; its pseudo-inverse, computed with
    lstsq's cut-off, also covers a singular I - A), then the output match is polished (lstsq on a
    nearly singular system can leave a tiny residual): x + c (target - c x) / (c c).
    """
    n = a.shape[0]
    if n == 0:
        return [], []
    m = np.eye(n) - a
    if not np.any(c):
        steady = np.linalg.lstsq(m, np.eye(n), rcond=None)[0] @ b[:, 0]
        return [float(v) for v in steady], [0.0] * n
    kkt = np.zeros((n + 1, n + 1))
    kkt[:n, :n] = m.T @ m
    kkt[:n, n] = c[0]
    kkt[n, :n] = c[0]
    pinv = np.linalg.lstsq(kkt, np.eye(n + 1), rcond=None)[0][:n]
    raw_u = pinv[:, :n] @ (m.T @ b[:, 0])
    raw_t = pinv[:, n]
    cv = c[0]
    cc = float(cv @ cv)
    g_u = raw_u - cv * float(cv @ raw_u) / cc
    g_t = raw_t + cv * (1.0 - float(cv @ raw_t)) / cc
    return [float(v) for v in g_u], [float(v) for v in g_t]


def _compile_step(
    a: list[list[float]], b: list[float], c: list[float], d: float
) -> Callable[[DiscreteStateSpace, float], float]:
    """`step` unrolled for these matrices, their entries as literals.

    Same sums in the same order as the matrix products (y = D u + C_0 x_0 + C_1 x_1 + ...,
    x'_i = B_i u + A_i0 x_0 + ...), so the result is bit-for-bit that of the loops, without the
    per-sample loop and indexing overhead (the tick runs this for every torque sample).
    """
    n = len(b)
    xs = [f"x{j}" for j in range(n)]

    def dot(first: str, coefficients: list[float]) -> str:
        return " + ".join([first] + [f"({v!r}) * {x}" for v, x in zip(coefficients, xs, strict=True)])

    lines = ["def step(self, u):"]
    if n:
        lines.append(f"    {', '.join(xs)}, = self._x")
    lines.append(f"    y = {dot(f'({d!r}) * u', c)}")
    rows = [dot(f"({b[i]!r}) * u", a[i]) for i in range(n)]
    lines.append(f"    self._x = [{', '.join(rows)}]")
    lines.append("    return y")
    namespace: dict[str, Callable[[DiscreteStateSpace, float], float]] = {}
    exec("\n".join(lines) + "\n", namespace)  # generated from finite float literals
    return namespace["step"]


def _balancing_transform(a: FloatArray) -> FloatArray:
    """Diagonal similarity T (powers of 2) with T^-1 A T balanced (LAPACK gebal via scipy)."""
    _, t = linalg.matrix_balance(a, permute=False, separate=False)
    return np.asarray(t, dtype=np.float64)
