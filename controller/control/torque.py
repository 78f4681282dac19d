"""Velocity-sourced torque controllers: tau_d, tau_measured -> motor velocity set-point [rad/s].

The SEA is driven through the EPOS velocity loop (CEP 2015 sec. 4.2, after Robinson 2000): the torque
controller outputs omega_m^d and the spring turns the resulting worm-wheel motion into torque.

Every controller outputs omega_m^d in rad/s at the motor shaft; the drive layer turns it into the
drive's own units (controller/control/drive_units.py). K(s) of CEP 2015 / ICAR is designed for the
eq. 14 plant, whose input is omega_m^d in rad/s, and published as run on an EPOS that takes rpm. How
its output number becomes rad/s is `VelocityCommandScaling`, applied once at the controller's output
(`_ErrorDrivenController`), so K keeps its published form:

* PHYSICAL: the K output is rad/s. This is the loop the H-infinity design assumes. On the ideal
  eq. 14 plant with one sample of transport delay it is unstable at 200 Hz and stable at 1 kHz (see
  design_check.py); with the 50 Hz measurement filter it is marginal even at 1 kHz.
* NUMERIC_RPM (default): the number K outputs was sent as rpm, i.e. the loop gain is 2 pi / 60 below
  the design. The paper ran K at 200 Hz with the 50 Hz filter and measured 6.8-9.6 Hz torque
  bandwidths; only this convention gives a stable 200 Hz loop and bandwidths of that order
  (design_check with a 10-20 Hz first-order drive loop: about 5.4-7.6 Hz for the published K), so it
  is taken as the convention the published controller was run with.

The PI and disturbance-observer controllers are designed here directly in rad/s, so they need no
convention.

Every controller is a linear filter run by `DiscreteStateSpace`; `feedback_model()` exposes the path
from (-measured torque) to the set-point and `reference_model()` the path from the desired torque,
so design_check.py can verify the sampled loop before the controller is enabled. The output is
saturated at the motor's maximum speed (CEP 2015 sec. 3: 8200 rpm, 858.7 rad/s); the safety supervisor
applies the patient's tighter limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np
import numpy.typing as npt
from scipy import linalg

from controller.contract.orthosis import ORTHOSIS
from controller.control.drive_units import RAD_PER_S_PER_RPM
from controller.control.hinf_store import StoredHinfController, load_design
from controller.control.published import PUBLISHED_K
from controller.control.statespace import DiscreteStateSpace
from controller.errors import CommandRejected, ConfigurationError, ControlDesignError, DeviceError
from controller.modes import TorqueControllerKind

#: Maxon RE 40 maximum speed (CEP 2015 sec. 3).
MOTOR_MAX_SPEED_RAD_PER_S = ORTHOSIS.motor_max_speed_rad_per_s

FloatArray = npt.NDArray[np.float64]


class VelocityCommandScaling(StrEnum):
    """What the number a published K(s) outputs means, in rad/s (see the module docstring)."""

    PHYSICAL = "physical"
    NUMERIC_RPM = "numeric_rpm"

    @property
    def rad_per_s_per_unit(self) -> float:
        return 1.0 if self is VelocityCommandScaling.PHYSICAL else RAD_PER_S_PER_RPM


class HinfSource(StrEnum):
    PUBLISHED = "published"  # ICAR eq. 14
    SYNTHESISED = "synthesised"  # hinf.py with CEP 2015 Table 4 weights, from hinf_design.json


class TorqueController(Protocol):
    """Common interface of the torque controllers."""

    @property
    def kind(self) -> TorqueControllerKind: ...

    @property
    def dt_s(self) -> float: ...

    def update(self, desired_torque_nm: float, measured_torque_nm: float, dt: float) -> float:
        """Motor velocity set-point in rad/s for this tick."""
        ...

    def reset_bumpless(
        self,
        current_output_rad_per_s: float,
        desired_torque_nm: float = 0.0,
        measured_torque_nm: float = 0.0,
    ) -> None:
        """Initialise the state so the next output continues from `current_output_rad_per_s`."""
        ...

    def feedback_model(self) -> DiscreteStateSpace:
        """(-measured torque) [N m] -> set-point [rad/s], for the design check (fresh copy)."""
        ...

    def reference_model(self) -> DiscreteStateSpace:
        """desired torque [N m] -> set-point [rad/s] with the measurement at zero (fresh copy)."""
        ...


def _check_inputs(desired_torque_nm: float, measured_torque_nm: float, dt: float, nominal_dt: float) -> None:
    if not math.isfinite(desired_torque_nm):
        raise CommandRejected(
            f"desired_torque_nm={desired_torque_nm}: must be finite", field="desired_torque_nm"
        )
    if not math.isfinite(measured_torque_nm):
        raise DeviceError(f"measured_torque_nm={measured_torque_nm}: torque estimate is not finite")
    # The filters are discretised at the nominal period; a late tick is tolerated (the safety
    # supervisor watches overruns), a grossly wrong dt means the loop is misconfigured.
    if not (math.isfinite(dt) and 0.0 < dt <= 10.0 * nominal_dt):
        raise ConfigurationError(f"dt={dt}: must be finite, > 0 and at most 10 x the nominal {nominal_dt} s")


_isfinite = math.isfinite


def _clamp(rad_per_s: float) -> float:
    return max(-MOTOR_MAX_SPEED_RAD_PER_S, min(MOTOR_MAX_SPEED_RAD_PER_S, rad_per_s))


class _ErrorDrivenController:
    """u = g K(z) (r - y) with an optional prefilter on r: the shape shared by all three controllers.

    `rad_per_s_per_unit` (g): what one unit of K's output is in rad/s; 1 for a K designed in rad/s.
    """

    def __init__(
        self,
        kind: TorqueControllerKind,
        feedback: DiscreteStateSpace,
        prefilter: DiscreteStateSpace | None = None,
        rad_per_s_per_unit: float = 1.0,
    ) -> None:
        self._kind = kind
        self._k = feedback
        self._pre = prefilter
        self._g = rad_per_s_per_unit
        self._max_dt_s = 10.0 * feedback.dt_s  # update()'s input check, every tick
        self._k_matrices = (feedback.A, feedback.B, feedback.C, feedback.D)
        self._pre_matrices = (
            None if prefilter is None else (prefilter.A, prefilter.B, prefilter.C, prefilter.D)
        )

    @property
    def kind(self) -> TorqueControllerKind:
        return self._kind

    @property
    def dt_s(self) -> float:
        return self._k.dt_s

    def update(self, desired_torque_nm: float, measured_torque_nm: float, dt: float) -> float:
        # One combined test per tick; the detailed checks name the culprit when it fails.
        if not (
            _isfinite(desired_torque_nm) and _isfinite(measured_torque_nm) and 0.0 < dt <= self._max_dt_s
        ):
            _check_inputs(desired_torque_nm, measured_torque_nm, dt, self._k.dt_s)
        pre = self._pre
        reference_nm = desired_torque_nm if pre is None else pre.step(desired_torque_nm)
        u = self._k.step(reference_nm - measured_torque_nm) * self._g  # x 1.0 is exact
        if u > MOTOR_MAX_SPEED_RAD_PER_S:
            return MOTOR_MAX_SPEED_RAD_PER_S
        if u < -MOTOR_MAX_SPEED_RAD_PER_S:
            return -MOTOR_MAX_SPEED_RAD_PER_S
        return u

    def reset_bumpless(
        self,
        current_output_rad_per_s: float,
        desired_torque_nm: float = 0.0,
        measured_torque_nm: float = 0.0,
    ) -> None:
        for name, v in (
            ("current_output_rad_per_s", current_output_rad_per_s),
            ("desired_torque_nm", desired_torque_nm),
            ("measured_torque_nm", measured_torque_nm),
        ):
            if not math.isfinite(v):
                raise CommandRejected(f"{name}={v}: must be finite", field=name)
        if self._pre is not None:
            # Prefilter at steady state for the present desired torque (unit DC gain).
            self._pre.initialise_bumpless(desired_torque_nm, desired_torque_nm * self._pre.dc_gain())
        self._k.initialise_bumpless(
            desired_torque_nm - measured_torque_nm, _clamp(current_output_rad_per_s) / self._g
        )

    def feedback_model(self) -> DiscreteStateSpace:
        a, b, c, d = self._k_matrices
        g = self._g
        return DiscreteStateSpace(a, b, c * g, d * g, self._k.dt_s)

    def reference_model(self) -> DiscreteStateSpace:
        k = self.feedback_model()
        if self._pre_matrices is None:
            return k
        pa, pb, pc, pd = self._pre_matrices
        # Series: prefilter then K.
        n1, n2 = pa.shape[0], k.A.shape[0]
        a = np.block([[pa, np.zeros((n1, n2))], [k.B @ pc, k.A]])
        b = np.vstack([pb, k.B @ pd])
        c = np.hstack([k.D @ pc, k.C])
        return DiscreteStateSpace(a, b, c, k.D @ pd, self._k.dt_s)


class HinfTorqueController(_ErrorDrivenController):
    """H-infinity K(z) (CEP 2015 sec. 4.3): Tustin discretisation of the published or synthesised K(s)."""

    def __init__(
        self,
        dt_s: float,
        *,
        source: HinfSource = HinfSource.PUBLISHED,
        spring_number: int = 3,
        scaling: VelocityCommandScaling = VelocityCommandScaling.NUMERIC_RPM,
        stored: StoredHinfController | None = None,
    ) -> None:
        self.source = source
        self.scaling = scaling
        # K as published or synthesised; its output's unit is the scaling's, turned into rad/s once.
        if source is HinfSource.PUBLISHED:
            k = DiscreteStateSpace.from_continuous_tf(np.array(PUBLISHED_K.num), PUBLISHED_K.den, dt_s)
        else:
            s = stored if stored is not None else load_design(spring_number)
            k = DiscreteStateSpace.from_continuous_ss(s.A, s.B, np.array(s.C), s.D, dt_s, method="tustin")
        super().__init__(TorqueControllerKind.HINF, k, rad_per_s_per_unit=scaling.rad_per_s_per_unit)


@dataclass(frozen=True, slots=True)
class PiGains:
    """u [rad/s] = kp e + ki integral(e), e in N m."""

    kp_rad_per_s_per_nm: float
    ki_rad_per_s_per_nm_s: float

    def __post_init__(self) -> None:
        for name in ("kp_rad_per_s_per_nm", "ki_rad_per_s_per_nm_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0e4):
                raise ConfigurationError(f"{name}={v}: must be finite, within [0, 1e4]")

    @classmethod
    def for_crossover(
        cls, stiffness_nm_per_rad: float, crossover_hz: float = 5.0, gear_ratio: float = ORTHOSIS.gear_ratio
    ) -> PiGains:
        """Loop shaping on tau = k_s omega_m / (N s): |L| = 1 at `crossover_hz`, integral corner a
        quarter of a decade below it, so the PI adds little phase lag at crossover."""
        wc = 2.0 * math.pi * crossover_hz
        kp = wc * gear_ratio / stiffness_nm_per_rad  # rad/s per N m
        return cls(kp_rad_per_s_per_nm=kp, ki_rad_per_s_per_nm_s=kp * wc / 4.0)


class PiTorqueController(_ErrorDrivenController):
    """Baseline PI on the torque error (Tustin integral)."""

    def __init__(self, dt_s: float, gains: PiGains) -> None:
        self.gains = gains
        k = DiscreteStateSpace.from_continuous_tf(
            [gains.kp_rad_per_s_per_nm, gains.ki_rad_per_s_per_nm_s], [1.0, 0.0], dt_s, method="tustin"
        )
        super().__init__(TorqueControllerKind.PI, k)


@dataclass(frozen=True, slots=True)
class DobDesign:
    """Kong 2009 structure adapted to a velocity-sourced SEA.

    Nominal plant, set-point [rad/s] -> torque [N m] with the knee held still (the drive's velocity
    loop taken as first order): P_n(s) = b / (s (tau_v s + 1)), b = k_s / N.
    """

    stiffness_nm_per_rad: float
    velocity_loop_bandwidth_hz: float = 15.0
    q_cutoff_hz: float = 20.0  # Kong 2009 sec. V: Q = 20 Hz low-pass
    #: LQ input weight, (N m)^2 per (rad/s)^2 (1e-3 per rpm^2); state weight diag(1, 0)
    lq_r: float = 1.0e-3 / RAD_PER_S_PER_RPM**2
    derivative_filter_hz: float = 100.0
    gear_ratio: float = ORTHOSIS.gear_ratio

    def __post_init__(self) -> None:
        checks = {
            "stiffness_nm_per_rad": (1.0, 1.0e4),
            "velocity_loop_bandwidth_hz": (0.5, 1000.0),
            "q_cutoff_hz": (0.5, 500.0),
            "lq_r": (1.0e-10, 1.0e5),
            "derivative_filter_hz": (1.0, 5000.0),
            "gear_ratio": (1.0, 1000.0),
        }
        for name, (lo, hi) in checks.items():
            v = getattr(self, name)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ConfigurationError(f"{name}={v}: must be finite, within [{lo}, {hi}]")

    @classmethod
    def for_loop_rate(cls, stiffness_nm_per_rad: float, loop_rate_hz: float) -> DobDesign:
        """Kong's 20 Hz Q-filter where the loop rate allows it, else loop_rate / 25.

        At 200 Hz with one sample of delay and the 50 Hz measurement filter, a 20 Hz Q pushes the
        crossover to 13-20 Hz and leaves under 2 dB of gain margin (design_check); 8 Hz leaves about
        8 dB and 35 deg with a 10 Hz drive loop.
        """
        return cls(stiffness_nm_per_rad=stiffness_nm_per_rad, q_cutoff_hz=min(20.0, loop_rate_hz / 25.0))

    def plant_gain(self) -> float:
        return self.stiffness_nm_per_rad / self.gear_ratio

    def lq_pd_gains(self) -> tuple[float, float]:
        """LQ-optimal PD (Kong 2009 eq. 14-16) on x = [tau, dtau/dt] of P_n: u = -kp tau - kd dtau/dt."""
        tv = 1.0 / (2.0 * math.pi * self.velocity_loop_bandwidth_hz)
        a = np.array([[0.0, 1.0], [0.0, -1.0 / tv]])
        b = np.array([[0.0], [self.plant_gain() / tv]])
        q = np.diag([1.0, 0.0])
        r = np.array([[self.lq_r]])
        p = linalg.solve_continuous_are(a, b, q, r)
        k = np.linalg.solve(r, b.T @ p)
        return float(k[0, 0]), float(k[0, 1])

    def filters(self) -> tuple[tuple[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]:
        """Continuous (feedback, prefilter) transfer functions of the equivalent error-driven form.

        With C the PD, Q the 2nd-order Butterworth Q-filter, P_F = P_n,closed^-1 Q (Kong eq. 25 with
        P* = Q) and the DOB d_hat = Q (P_n^-1 y - u):
            u = [C P_F r - (C + Q P_n^-1) y] / (1 - Q)
              = H(s) [Pre(s) r - y],  H = (C + Q P_n^-1)/(1 - Q),  Pre = C P_F / (C + Q P_n^-1).
        """
        kp, kd = self.lq_pd_gains()
        tv = 1.0 / (2.0 * math.pi * self.velocity_loop_bandwidth_hz)
        bgain = self.plant_gain()
        wq = 2.0 * math.pi * self.q_cutoff_hz
        wf = 2.0 * math.pi * self.derivative_filter_hz
        # Polynomials in descending powers of s.
        q_num = np.array([wq * wq])
        q_den = np.array([1.0, math.sqrt(2.0) * wq, wq * wq])
        c_num = np.array([kp / wf + kd, kp])  # kp + kd s/(s/wf + 1) = ((kp/wf + kd) s + kp)/(s/wf + 1)
        c_den = np.array([1.0 / wf, 1.0])
        pn_num = np.array([bgain])
        pn_den = np.array([tv, 1.0, 0.0])
        # C + Q / P_n  = c_num/c_den + q_num pn_den / (q_den pn_num)
        s_num = np.polyadd(
            np.polymul(c_num, np.polymul(q_den, pn_num)), np.polymul(np.polymul(q_num, pn_den), c_den)
        )
        s_den = np.polymul(c_den, np.polymul(q_den, pn_num))
        # 1 - Q = (q_den - q_num)/q_den
        omq_num = np.polysub(q_den, q_num)
        h_num = np.polymul(s_num, q_den)
        h_den = np.polymul(s_den, omq_num)
        # P_n,closed = C P_n / (1 + C P_n); P_F = Q / P_n,closed = Q (1 + C P_n)/(C P_n)
        cp_num = np.polymul(c_num, pn_num)
        cp_den = np.polymul(c_den, pn_den)
        pf_num = np.polymul(q_num, np.polyadd(cp_den, cp_num))
        pf_den = np.polymul(q_den, cp_num)
        # Pre = C P_F / (C + Q/P_n)
        pre_num = np.polymul(np.polymul(c_num, pf_num), s_den)
        pre_den = np.polymul(np.polymul(c_den, pf_den), s_num)
        return _minimal(np.asarray(h_num, dtype=np.float64), np.asarray(h_den, dtype=np.float64)), _minimal(
            np.asarray(pre_num, dtype=np.float64), np.asarray(pre_den, dtype=np.float64)
        )


def _minimal(num: FloatArray, den: FloatArray, tol: float = 1e-6) -> tuple[FloatArray, FloatArray]:
    """Cancel common roots (relative tolerance) and normalise the leading denominator coefficient."""
    num = np.trim_zeros(np.asarray(num, dtype=np.float64), "f")
    den = np.trim_zeros(np.asarray(den, dtype=np.float64), "f")
    zn = list(np.roots(num)) if num.size > 1 else []
    zd = list(np.roots(den)) if den.size > 1 else []
    keep_n: list[complex] = []
    for z in zn:
        match = next((i for i, p in enumerate(zd) if abs(p - z) <= tol * max(1.0, abs(z))), None)
        if match is None:
            keep_n.append(z)
        else:
            zd.pop(match)
    gain = num[0] / den[0]
    new_num = np.real(np.poly(keep_n)) * gain if keep_n else np.array([gain])
    new_den = np.real(np.poly(zd)) if zd else np.array([1.0])
    return np.asarray(new_num, dtype=np.float64), np.asarray(new_den, dtype=np.float64)


class DobTorqueController(_ErrorDrivenController):
    """Kong 2009: LQ-optimal PD + feedforward P_F + disturbance observer with a 20 Hz Q-filter.

    Adaptation to the velocity-sourced SEA of CEP 2015 (Kong's motor is torque-sourced and its loop
    closes on motor angle): the nominal model is the velocity-commanded actuator with the knee held
    still, P_n = b / (s (tau_v s + 1)) from rad/s to torque, so the PD acts on the torque error and its
    output is a velocity set-point; knee motion and friction are the disturbance the DOB estimates
    and cancels below the Q cut-off. The three blocks are linear, so they are run as one equivalent
    error-driven filter with a prefilter (see `DobDesign.filters`); this also removes the algebraic
    loop of the DOB's Q(u) path. The 1/(1 - Q) factor gives integral action.
    """

    def __init__(self, dt_s: float, design: DobDesign) -> None:
        self.design = design
        (h_num, h_den), (pre_num, pre_den) = design.filters()
        for name, den in (("feedback", h_den), ("prefilter", pre_den)):
            poles = np.roots(den) if den.size > 1 else np.array([])
            if np.any(poles.real > 1e-9 * max(1.0, float(np.abs(poles).max(initial=0.0)))):
                raise ControlDesignError(f"disturbance-observer {name} filter is unstable: poles {poles}")
        k = DiscreteStateSpace.from_continuous_tf(h_num, h_den, dt_s, method="tustin")
        pre = DiscreteStateSpace.from_continuous_tf(pre_num, pre_den, dt_s, method="tustin")
        super().__init__(TorqueControllerKind.DOB, k, pre)


def make_torque_controller(
    kind: TorqueControllerKind,
    dt_s: float,
    *,
    spring_number: int = 3,
    stiffness_nm_per_rad: float = 105.0,
    hinf_source: HinfSource = HinfSource.PUBLISHED,
    scaling: VelocityCommandScaling = VelocityCommandScaling.NUMERIC_RPM,
) -> TorqueController:
    """The default controller of each kind for a spring."""
    if kind is TorqueControllerKind.HINF:
        return HinfTorqueController(dt_s, source=hinf_source, spring_number=spring_number, scaling=scaling)
    if kind is TorqueControllerKind.PI:
        return PiTorqueController(dt_s, PiGains.for_crossover(stiffness_nm_per_rad))
    return DobTorqueController(dt_s, DobDesign.for_loop_rate(stiffness_nm_per_rad, 1.0 / dt_s))


def switch_bumpless(
    new: TorqueController,
    current_output_rad_per_s: float,
    desired_torque_nm: float,
    measured_torque_nm: float,
) -> TorqueController:
    """Hand over to `new` so that its first set-point continues from the old controller's."""
    new.reset_bumpless(current_output_rad_per_s, desired_torque_nm, measured_torque_nm)
    return new
