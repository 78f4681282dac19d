"""Enable-time check of a torque loop: discrete closed-loop stability and margins.

The loop, at the control rate f_s = 1/T:

    tau_d ─►(+)─e─► K(z) ─u[rad/s]─► z^-d ─► P_zoh(z) ─tau─► F(z) ─tau_meas─┐
             ▲(-)                                                            │
             └───────────────────────────────────────────────────────────────┘

P is the fixed-load actuator (CEP 2015 eq. 14, or a first-order inner velocity loop of the drive
followed by the spring integrator), driven in rad/s and discretised with a zero-order hold; z^-d is
the transport delay in samples (one sample: the set-point computed in tick k is applied at the next
SYNC); F is the 2nd-order 50 Hz Butterworth on the torque estimate (CEP 2015 sec. 4.1).

Stability comes from the eigenvalues of the closed-loop state matrix. Margins come from the loop
transfer L(e^{jwT}) = K F P z^-d on a dense logarithmic grid up to the Nyquist frequency, with
crossings refined by interpolation: control.stability_margins reports spurious crossovers on such
sampled loops with an integrator and a delay, so it is not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import signal

from controller.control.filters import Biquad
from controller.control.published import TORQUE_FILTER_CUTOFF_HZ, ActuatorModel
from controller.control.statespace import DiscreteStateSpace
from controller.control.torque import TorqueController
from controller.errors import ControlDesignError

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]
_Ss = tuple[FloatArray, FloatArray, FloatArray, FloatArray]


@dataclass(frozen=True, slots=True)
class DesignCheck:
    """Outcome of `check_loop`; margins are inf when the loop never crosses."""

    stable: bool
    gain_margin_db: float
    phase_margin_deg: float
    crossover_hz: float
    reason: str
    spectral_radius: float = math.nan  # largest |eigenvalue| of the closed loop
    bandwidth_hz: float = math.nan  # -3 dB of tau / tau_d (nan when unstable)


@dataclass(frozen=True, slots=True)
class LoopPlant:
    """Continuous fixed-load plant from motor velocity set-point [rad/s] to spring torque [N m].

    With `inner_loop_bandwidth_hz` None, the drive's velocity loop is the PI of CEP 2015 eq. 9 inside
    eq. 14. With a bandwidth, the drive loop is taken as first order, omega_m = omega_d / (s/w_v + 1),
    and tau = k_s omega_m / (N s) with the knee held still.
    """

    model: ActuatorModel
    inner_loop_bandwidth_hz: float | None = None
    #: The drive's velocity loop feeds back the velocity as the drive measures it: averaged over this
    #: window (the EPOS without 0x2008 bit 3: counts per 1 ms, controller.device.epos_objects), taken
    #: as a half-window delay (first-order Pade). 0: the exact velocity of eq. 14.
    velocity_average_s: float = 0.0

    def transfer_function(self) -> tuple[FloatArray, FloatArray]:
        if self.inner_loop_bandwidth_hz is None and self.velocity_average_s > 0.0:
            return _averaged_velocity_plant(self)
        if self.inner_loop_bandwidth_hz is None:
            return self.model.fixed_load_plant()
        fv = self.inner_loop_bandwidth_hz
        if not (math.isfinite(fv) and fv > 0.0):
            raise ControlDesignError(f"inner_loop_bandwidth_hz={fv}: must be finite and > 0")
        wv = 2.0 * math.pi * fv
        k = self.model.stiffness_nm_per_rad / self.model.gear_ratio
        return np.array([k * wv]), np.array([1.0, wv, 0.0])


def _averaged_velocity_plant(plant: LoopPlant) -> tuple[FloatArray, FloatArray]:
    """Eq. 14 with the velocity PI fed back M(s) omega_m, M = (1 - s tau)/(1 + s tau), tau = T/4.

    tau_l / omega_d = N k_t k_s (k_p s + k_i)(1 + s tau) /
                      (s [(J s^2 + B s + k_s)(1 + s tau) + N^2 k_t (k_p s + k_i)(1 - s tau)])
    (rad/s in, N m out). With tau = 0 it is eq. 14 exactly.
    """
    m = plant.model
    window = plant.velocity_average_s
    if not (math.isfinite(window) and 0.0 < window <= 0.01):
        raise ControlDesignError(f"velocity_average_s={window}: must lie in (0, 0.01] s")
    tau = window / 4.0
    n, ks, kt = m.gear_ratio, m.stiffness_nm_per_rad, m.torque_constant
    pi = np.array([m.velocity_kp, m.velocity_ki])
    lead, lag = np.array([tau, 1.0]), np.array([-tau, 1.0])
    mech = np.array([m.inertia_kg_m2, m.damping_nm_s_per_rad, ks])
    num = n * kt * ks * np.polymul(pi, lead)
    den = np.polymul(np.polyadd(np.polymul(mech, lead), n * n * kt * np.polymul(pi, lag)), [1.0, 0.0])
    return np.asarray(num / den[0], dtype=np.float64), np.asarray(den / den[0], dtype=np.float64)


def _series(first: _Ss, second: _Ss) -> _Ss:
    a1, b1, c1, d1 = first
    a2, b2, c2, d2 = second
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.block([[a1, np.zeros((n1, n2))], [b2 @ c1, a2]])
    b = np.vstack([b1, b2 @ d1])
    c = np.hstack([d2 @ c1, c2])
    return a, b, c, d2 @ d1


def _delay(samples: int) -> _Ss:
    if samples == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1))
    a = np.eye(samples, k=-1)
    b = np.zeros((samples, 1))
    b[0, 0] = 1.0
    c = np.zeros((1, samples))
    c[0, -1] = 1.0
    return a, b, c, np.zeros((1, 1))


def _ss_of(sys: DiscreteStateSpace) -> _Ss:
    return (np.array(sys.A), np.array(sys.B), np.array(sys.C), np.array(sys.D))


def _freq(ss: _Ss, z: ComplexArray) -> ComplexArray:
    a, b, c, d = ss
    if a.shape[0] == 0:
        return np.full(z.shape, d[0, 0], dtype=np.complex128)
    num, den = signal.ss2tf(a, b, c, d)
    return np.asarray(np.polyval(num[0], z) / np.polyval(den, z), dtype=np.complex128)


def _interp_log_f(f: FloatArray, y: FloatArray, i: int) -> float:
    """Frequency where y crosses zero between grid points i and i+1 (linear in log f)."""
    y0, y1 = y[i], y[i + 1]
    t = y0 / (y0 - y1) if y0 != y1 else 0.5
    return float(math.exp(math.log(f[i]) + t * (math.log(f[i + 1]) - math.log(f[i]))))


def check_loop(
    controller: DiscreteStateSpace,
    plant: LoopPlant,
    *,
    delay_samples: int = 1,
    measurement_cutoff_hz: float | None = TORQUE_FILTER_CUTOFF_HZ,
    reference_path: DiscreteStateSpace | None = None,
    grid_points: int = 20000,
) -> DesignCheck:
    """Stability and margins of the sampled torque loop.

    `controller` maps the torque error (or minus the measured torque) in N m to the velocity
    set-point in rad/s at the controller's sample time. `reference_path` maps tau_d to the set-point
    when it differs from `controller` (feedforward structures); it only affects the bandwidth.
    """
    dt = controller.dt_s
    if delay_samples < 0 or delay_samples > 20:
        raise ControlDesignError(f"delay_samples={delay_samples}: must lie in [0, 20]")
    num, den = plant.transfer_function()
    ap, bp, cp, dp, _ = signal.cont2discrete(signal.tf2ss(num, den), dt, method="zoh")
    plant_ss: _Ss = (ap, bp, cp, dp)
    if measurement_cutoff_hz is None:
        filt_ss: _Ss = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1)))
    else:
        (b0, b1, b2), (_, a1, a2) = Biquad.butterworth_lowpass(measurement_cutoff_hz, 1.0 / dt).coefficients
        fa, fb, fc, fd = signal.tf2ss([b0, b1, b2], [1.0, a1, a2])
        filt_ss = (fa, fb, fc, fd)
    k_ss = _ss_of(controller)
    forward = _series(_series(k_ss, _delay(delay_samples)), plant_ss)  # e -> tau
    loop = _series(forward, filt_ss)  # e -> tau_meas
    a, b, c, d = loop
    if abs(1.0 + d[0, 0]) < 1e-12:
        raise ControlDesignError("loop has an algebraic loop with gain -1: not well posed")
    a_cl = a - b @ c / (1.0 + d[0, 0])
    radius = float(np.max(np.abs(np.linalg.eigvals(a_cl)))) if a_cl.size else 0.0
    stable = radius < 1.0 - 1e-12

    nyquist = 0.5 / dt
    f = np.logspace(math.log10(1e-3), math.log10(nyquist * (1.0 - 1e-6)), grid_points)
    z = np.exp(1j * 2.0 * np.pi * f * dt)
    k_f = _freq(k_ss, z)
    p_f = _freq(plant_ss, z) * z ** (-delay_samples)
    f_f = _freq(filt_ss, z)
    loop_f = k_f * p_f * f_f

    # Gain crossovers: |L| = 1.
    mag = np.abs(loop_f)
    logmag = np.log(mag)
    pm = math.inf
    crossover = math.nan
    for i in np.nonzero(np.sign(logmag[:-1]) != np.sign(logmag[1:]))[0]:
        fc = _interp_log_f(f, logmag, int(i))
        t = (math.log(fc) - math.log(f[i])) / (math.log(f[i + 1]) - math.log(f[i]))
        lc = loop_f[i] + t * (loop_f[i + 1] - loop_f[i])
        margin = 180.0 - abs(math.degrees(float(np.angle(lc))))
        if margin < pm:
            pm, crossover = margin, fc
    # Phase crossovers: L crosses the negative real axis; keep the smallest upward gain margin.
    gm = math.inf
    im = loop_f.imag
    for i in np.nonzero(np.sign(im[:-1]) != np.sign(im[1:]))[0]:
        fc = _interp_log_f(f, im, int(i))
        t = (math.log(fc) - math.log(f[i])) / (math.log(f[i + 1]) - math.log(f[i]))
        lc = loop_f[i] + t * (loop_f[i + 1] - loop_f[i])
        if lc.real < 0.0 and abs(lc) < 1.0:
            gm = min(gm, -20.0 * math.log10(abs(lc)))
    # Also at Nyquist, where the phase of a real-coefficient loop is 0 or 180 degrees.
    if loop_f[-1].real < 0.0 and abs(loop_f[-1]) < 1.0:
        gm = min(gm, -20.0 * math.log10(abs(loop_f[-1])))

    bandwidth = math.nan
    if stable:
        r_f = k_f if reference_path is None else _freq(_ss_of(reference_path), z)
        t_f = np.abs(r_f * p_f / (1.0 + loop_f))
        below = np.nonzero(t_f < t_f[0] / math.sqrt(2.0))[0]
        bandwidth = float(f[below[0]]) if below.size else nyquist

    if stable:
        reason = (
            f"stable at {1.0 / dt:.0f} Hz with {delay_samples} sample(s) of delay: gain margin "
            f"{gm:.1f} dB, phase margin {pm:.1f} deg at {crossover:.1f} Hz"
        )
    else:
        reason = (
            f"closed loop unstable at {1.0 / dt:.0f} Hz with {delay_samples} sample(s) of delay: "
            f"largest closed-loop pole |z| = {radius:.3f}"
        )
    return DesignCheck(
        stable=stable,
        gain_margin_db=gm,
        phase_margin_deg=pm,
        crossover_hz=crossover,
        reason=reason,
        spectral_radius=radius,
        bandwidth_hz=bandwidth,
    )


def check_torque_controller(
    controller: TorqueController,
    plant: LoopPlant,
    *,
    delay_samples: int = 1,
    measurement_cutoff_hz: float | None = TORQUE_FILTER_CUTOFF_HZ,
) -> DesignCheck:
    """`check_loop` for a torque controller of torque.py (its feedback and reference paths)."""
    return check_loop(
        controller.feedback_model(),
        plant,
        delay_samples=delay_samples,
        measurement_cutoff_hz=measurement_cutoff_hz,
        reference_path=controller.reference_model(),
    )


def require_enable_allowed(check: DesignCheck, min_gm_db: float = 6.0, min_pm_deg: float = 30.0) -> None:
    """Raise ControlDesignError unless the loop is stable with at least the given margins."""
    if not check.stable:
        raise ControlDesignError(check.reason)
    if not check.gain_margin_db >= min_gm_db:
        raise ControlDesignError(
            f"gain margin {check.gain_margin_db:.1f} dB below the minimum {min_gm_db:.1f} dB ({check.reason})"
        )
    if not check.phase_margin_deg >= min_pm_deg:
        raise ControlDesignError(
            f"phase margin {check.phase_margin_deg:.1f} deg below the minimum {min_pm_deg:.1f} deg "
            f"({check.reason})"
        )
