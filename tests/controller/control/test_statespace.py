import math

import numpy as np
import pytest
from scipy import signal

from controller.control.published import PUBLISHED_K
from controller.control.statespace import DiscreteStateSpace
from controller.errors import ConfigurationError


def test_first_order_zoh_matches_exact_step_response() -> None:
    # 1/(tau s + 1) under ZOH: y[k] = 1 - exp(-k dt / tau) for a unit step.
    tau, dt = 0.05, 0.005
    f = DiscreteStateSpace.from_continuous_tf([1.0], [tau, 1.0], dt, method="zoh")
    ys = [f.step(1.0) for _ in range(50)]
    expected = [1.0 - math.exp(-k * dt / tau) for k in range(50)]
    assert np.allclose(ys, expected, atol=1e-12)


def test_matches_scipy_dlsim_for_published_k() -> None:
    dt = 0.001
    k = DiscreteStateSpace.from_continuous_tf(PUBLISHED_K.num, PUBLISHED_K.den, dt)
    numd, dend, _ = signal.cont2discrete((PUBLISHED_K.num, PUBLISHED_K.den), dt, method="bilinear")
    u = np.sin(np.arange(400) * 0.05) + 0.3
    _, y_ref = signal.dlsim((numd.ravel(), dend, dt), u)
    y = [k.step(float(v)) for v in u]
    assert np.allclose(y, y_ref.ravel(), rtol=1e-7, atol=1e-6 * np.abs(y_ref).max())


def test_dc_gain_and_frequency_response() -> None:
    k = DiscreteStateSpace.from_continuous_tf(PUBLISHED_K.num, PUBLISHED_K.den, 0.001)
    assert k.dc_gain() == pytest.approx(3.7e8 / 9.373e5, rel=1e-9)
    # Tustin maps s = j w to the unit circle with warping; at 10 Hz and 1 kHz it is tiny.
    w = 2 * math.pi * 10.0
    s = 1j * w
    cont = np.polyval(PUBLISHED_K.num, s) / np.polyval(PUBLISHED_K.den, s)
    disc = k.frequency_response([10.0])[0]
    assert abs(disc - cont) / abs(cont) < 1e-2


def test_matrices_are_read_only() -> None:
    k = DiscreteStateSpace.from_continuous_tf([1.0], [1.0, 1.0], 0.01)
    with pytest.raises(ValueError):
        k.A[0, 0] = 5.0


def test_bumpless_without_integrator_starts_at_requested_output() -> None:
    k = DiscreteStateSpace.from_continuous_tf(PUBLISHED_K.num, PUBLISHED_K.den, 0.005)
    k.initialise_bumpless(0.2, 1500.0)
    assert k.step(0.2) == pytest.approx(1500.0, rel=1e-9)


def test_bumpless_with_integrator_holds_output_at_zero_error() -> None:
    # PI: (kp s + ki)/s has an integrator, so a steady state exists for any output at u = 0.
    pi = DiscreteStateSpace.from_continuous_tf([2.0, 10.0], [1.0, 0.0], 0.005, method="tustin")
    assert math.isinf(pi.dc_gain())
    pi.initialise_bumpless(0.0, 300.0)
    ys = [pi.step(0.0) for _ in range(100)]
    assert np.allclose(ys, 300.0, atol=1e-9)


def test_reset_and_static_gain() -> None:
    k = DiscreteStateSpace.from_continuous_tf([1.0], [1.0, 1.0], 0.01)
    k.step(1.0)
    k.step(1.0)
    assert any(v != 0.0 for v in k.state)
    k.reset()
    assert k.state == (0.0,)
    g = DiscreteStateSpace.gain(3.0, 0.01)
    assert g.step(2.0) == 6.0
    assert g.order == 0


def test_bad_input_is_refused() -> None:
    with pytest.raises(ConfigurationError, match="dt_s"):
        DiscreteStateSpace.from_continuous_tf([1.0], [1.0, 1.0], 0.0)
    with pytest.raises(ConfigurationError, match="improper"):
        DiscreteStateSpace.from_continuous_tf([1.0, 0.0, 0.0], [1.0, 1.0], 0.01)
    with pytest.raises(ConfigurationError, match="non-finite"):
        DiscreteStateSpace.from_continuous_tf([math.nan], [1.0, 1.0], 0.01)
    k = DiscreteStateSpace.from_continuous_tf([1.0], [1.0, 1.0], 0.01)
    with pytest.raises(ConfigurationError, match="state"):
        k.reset([1.0, 2.0])
    with pytest.raises(ConfigurationError, match="non-finite"):
        k.initialise_bumpless(math.inf, 0.0)


def test_runtime_module_does_not_import_design_tools() -> None:
    import subprocess
    import sys

    code = (
        "import sys; import controller.control.chain, controller.control.design_check; "
        "print(any(m in sys.modules for m in ('control', 'slycot')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("order", [0, 1, 3, 7])
def test_step_is_bit_for_bit_the_matrix_recursion(order: int) -> None:
    """The unrolled step sums in the order of x' = A x + B u, y = C x + D u, term by term."""
    rng = np.random.default_rng(order)
    a = rng.normal(size=(order, order)) * 0.3
    b, c, d = rng.normal(size=(order, 1)), rng.normal(size=(1, order)), rng.normal(size=(1, 1))
    f = DiscreteStateSpace(a, b, c, d, 0.005)
    x = [0.0] * order
    for _ in range(100):
        u = float(rng.normal())
        y = float(d[0, 0]) * u
        for i in range(order):
            y += float(c[0, i]) * x[i]
        new = []
        for i in range(order):
            acc = float(b[i, 0]) * u
            for j in range(order):
                acc += float(a[i, j]) * x[j]
            new.append(acc)
        x = new
        assert f.step(u) == y
        assert f.state == tuple(x)
