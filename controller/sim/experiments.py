"""The papers' torque experiments, run on the simulated orthosis through the lockstep path.

- Torque bandwidth (CEP 2015 sec. 4.3.1, Fig. 14): desired torque a chirp of 5 N m, 0 -> 20 -> 0 Hz
  in 20 s, repeated 4 times; H1 = S_xy / S_xx (Maia & Silva 1997) from scipy.signal.csd / welch;
  bandwidth where |H1| first falls below -3 dB.
- Torque tracking (CEP 2015 sec. 5.1, Fig. 19): a 6 N m, 0.1 Hz sine, rms of the torque error, with
  the leg held still (Fig. 19a) or with a compliant seated leg that the torque moves (Fig. 19b).

The controller is the published K(s) of ICAR eq. 14 in the velocity-sourced cascade at 200 Hz with
the torque estimate of CEP 2015 sec. 4.1 (controller.control.sensing). The wiring of K's output to
the EPOS set-point is a parameter: the paper's figures are reproduced with K's output given to the
drive as rpm (`rpm_per_unit=1`), see docs/plant-calibration.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import signal

from controller.control.published import PUBLISHED_K, PUBLISHED_LOOP_RATE_HZ
from controller.control.sensing import SpringCalibration, TorqueSensing
from controller.control.statespace import DiscreteStateSpace
from controller.device.drive_io import DriveCommand, DriveFeedback
from controller.errors import CalibrationError, ConfigurationError
from controller.plant.leg import THIGH_SEATED_RAD
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import PlantParameters, default_parameters
from controller.plant.patient import CompliantPatient, HeldPatient, Patient
from controller.sim.lockstep import CW_ENABLE_OPERATION, MAX_TARGET_RPM, SimulatedClock, run_lockstep

FloatArray = npt.NDArray[np.float64]
TorqueReference = Callable[[float], float]

#: CEP 2015 sec. 4.3.1 chirp.
CHIRP_AMPLITUDE_NM = 5.0
CHIRP_MAX_HZ = 20.0
CHIRP_SWEEP_S = 20.0  # 0 -> 20 -> 0 Hz
CHIRP_REPEATS = 4
#: CEP 2015 sec. 5.1 sine.
SINE_AMPLITUDE_NM = 6.0
SINE_FREQUENCY_HZ = 0.1


def chirp_reference(
    amplitude_nm: float = CHIRP_AMPLITUDE_NM, max_hz: float = CHIRP_MAX_HZ, sweep_s: float = CHIRP_SWEEP_S
) -> TorqueReference:
    """tau_d(t): linear chirp 0 -> max_hz in sweep_s/2, back to 0 in the next sweep_s/2, periodic.

    Each sweep holds a whole number of cycles when max_hz x sweep_s / 2 is an integer, so repeats
    join without a phase jump.
    """
    if not (math.isfinite(amplitude_nm) and math.isfinite(max_hz) and math.isfinite(sweep_s)):
        raise ConfigurationError("chirp: amplitude, frequency and sweep time must be finite")
    if max_hz <= 0.0 or sweep_s <= 0.0:
        raise ConfigurationError(f"chirp: max_hz={max_hz} and sweep_s={sweep_s} must be > 0")
    half = sweep_s / 2.0
    rate = max_hz / half  # Hz/s
    peak_phase = math.pi * rate * half * half  # 2 pi x cycles in the rising half

    def tau(t_s: float) -> float:
        u = t_s % sweep_s
        if u <= half:
            phase = math.pi * rate * u * u
        else:
            r = sweep_s - u
            phase = 2.0 * peak_phase - math.pi * rate * r * r
        return amplitude_nm * math.sin(phase)

    return tau


def sine_reference(
    amplitude_nm: float = SINE_AMPLITUDE_NM, frequency_hz: float = SINE_FREQUENCY_HZ
) -> TorqueReference:
    if not (math.isfinite(amplitude_nm) and math.isfinite(frequency_hz) and frequency_hz > 0.0):
        raise ConfigurationError(
            f"sine: amplitude {amplitude_nm} and frequency {frequency_hz} must be finite, > 0"
        )
    w = 2.0 * math.pi * frequency_hz
    return lambda t_s: amplitude_nm * math.sin(w * t_s)


class PublishedTorqueLoop:
    """The paper's torque loop as a lockstep tick: sensing -> K(z) -> motor velocity set-point.

    K(s) (ICAR eq. 14) is discretised with Tustin at the loop rate. `rpm_per_unit` converts K's
    output to the EPOS set-point; records desired and measured torque and the true spring torque.
    """

    def __init__(
        self,
        orthosis: SimulatedOrthosis,
        reference: TorqueReference,
        clock: SimulatedClock,
        *,
        spring_number: int,
        rate_hz: float = PUBLISHED_LOOP_RATE_HZ,
        rpm_per_unit: float = 1.0,
    ) -> None:
        if not (math.isfinite(rpm_per_unit) and rpm_per_unit > 0.0):
            raise ConfigurationError(f"rpm_per_unit={rpm_per_unit}: must be finite and > 0")
        self.orthosis = orthosis
        self.reference = reference
        self.clock = clock
        self.sensing = TorqueSensing(SpringCalibration.published(spring_number), rate_hz)
        self.k = DiscreteStateSpace.from_continuous_tf(
            PUBLISHED_K.num, PUBLISHED_K.den, 1.0 / rate_hz, "tustin"
        )
        self.rpm_per_unit = rpm_per_unit
        self.desired: list[float] = []
        self.measured: list[float] = []
        self.true: list[float] = []
        self.knee: list[float] = []

    def __call__(self, feedback: DriveFeedback) -> DriveCommand:
        sensed = self.sensing.update(feedback)
        tau_d = self.reference(feedback.timestamp_s)
        self.desired.append(tau_d)
        self.measured.append(sensed.torque_nm)
        self.true.append(self.orthosis.true_spring_torque_nm)
        self.knee.append(sensed.knee_angle_rad)
        u = self.k.step(tau_d - sensed.torque_nm) * self.rpm_per_unit
        rpm = max(-MAX_TARGET_RPM, min(MAX_TARGET_RPM, round(u)))
        return DriveCommand(controlword=CW_ENABLE_OPERATION, target_velocity_rpm=rpm)


@dataclass(frozen=True, slots=True)
class BandwidthResult:
    spring_number: int
    bandwidth_hz: float
    frequencies_hz: FloatArray
    h1: npt.NDArray[np.complex128]
    coherence: FloatArray
    duration_s: float


def h1_estimate(
    x: FloatArray, y: FloatArray, fs_hz: float, nperseg: int
) -> tuple[FloatArray, npt.NDArray[np.complex128], FloatArray]:
    """H1 = S_xy / S_xx and the ordinary coherence (CEP 2015 sec. 4.3.1), Hann windows, 50 % overlap."""
    f, sxy = signal.csd(x, y, fs=fs_hz, nperseg=nperseg)
    _, sxx = signal.welch(x, fs=fs_hz, nperseg=nperseg)
    _, coh = signal.coherence(x, y, fs=fs_hz, nperseg=nperseg)
    return np.asarray(f), np.asarray(sxy / sxx), np.asarray(coh)


def minus_3db_bandwidth_hz(
    freqs_hz: FloatArray,
    h: npt.NDArray[np.complex128],
    coherence: FloatArray | None = None,
    *,
    reference_gain: float = 1.0,
    min_hz: float = 0.5,
    min_coherence: float = 0.8,
    sustain_hz: float = 0.5,
) -> float:
    """Lowest frequency above min_hz from which |H| stays below reference_gain / sqrt(2) for sustain_hz.

    The reference is 0 dB: the torque loop's static gain is exactly 1 (the plant integrates the
    velocity set-point), and the chirp spends too little time below 1 Hz for a good estimate there.
    Bins with coherence below min_coherence are ignored, and a crossing must hold over sustain_hz,
    so that a single leaky bin is not read as the bandwidth (the paper read it off the Bode plot).
    The crossing is interpolated linearly between the two bins around it.
    """
    if not (math.isfinite(reference_gain) and reference_gain > 0.0):
        raise ConfigurationError(f"reference_gain={reference_gain}: must be finite and > 0")
    mag = np.abs(h)
    valid = freqs_hz >= min_hz
    if coherence is not None:
        valid &= coherence >= min_coherence
    idx = np.nonzero(valid)[0]
    if idx.size < 2:
        raise CalibrationError("bandwidth: fewer than two trustworthy frequencies above min_hz")
    f, m = freqs_hz[idx], mag[idx]
    level = reference_gain / math.sqrt(2.0)
    below = m < level
    for i in range(1, f.size):
        if not below[i] or below[i - 1]:
            continue
        span = (f >= f[i]) & (f <= f[i] + sustain_hz)
        if np.all(below[span]):
            f0, f1, m0, m1 = f[i - 1], f[i], m[i - 1], m[i]
            return float(f0 + (m0 - level) * (f1 - f0) / (m0 - m1))
    raise CalibrationError("bandwidth: |H| never falls below -3 dB in the measured range")


def chirp_bandwidth(
    spring_number: int,
    params: PlantParameters | None = None,
    *,
    repeats: int = CHIRP_REPEATS,
    sweep_s: float = CHIRP_SWEEP_S,
    amplitude_nm: float = CHIRP_AMPLITUDE_NM,
    rate_hz: float = PUBLISHED_LOOP_RATE_HZ,
    rpm_per_unit: float = 1.0,
    use_true_torque: bool = False,
) -> BandwidthResult:
    """CEP 2015 Fig. 14 on the simulator: leg held still, chirp on the desired torque, H1, -3 dB."""
    if repeats < 1:
        raise ConfigurationError(f"repeats={repeats}: must be >= 1")
    plant = (params or default_parameters()).with_spring(spring_number)
    orthosis = SimulatedOrthosis(plant, HeldPatient(), knee_angle_rad=0.0)
    clock = SimulatedClock()
    loop = PublishedTorqueLoop(
        orthosis,
        chirp_reference(amplitude_nm, CHIRP_MAX_HZ, sweep_s),
        clock,
        spring_number=spring_number,
        rate_hz=rate_hz,
        rpm_per_unit=rpm_per_unit,
    )
    duration = repeats * sweep_s
    run_lockstep(loop, orthosis, rate_hz, duration, clock)
    x = np.asarray(loop.desired)
    y = np.asarray(loop.true if use_true_torque else loop.measured)
    # Segments of half a sweep (one rising or falling pass) give 0.1 Hz resolution for 20 s sweeps.
    nperseg = round(rate_hz * sweep_s / 2.0)
    f, h1, coh = h1_estimate(x, y, rate_hz, nperseg)
    keep = f <= CHIRP_MAX_HZ
    f, h1, coh = f[keep], h1[keep], coh[keep]
    return BandwidthResult(spring_number, minus_3db_bandwidth_hz(f, h1, coh), f, h1, coh, duration)


@dataclass(frozen=True, slots=True)
class TrackingResult:
    spring_number: int
    leg_held: bool
    rms_error_nm: float
    knee_range_rad: float
    duration_s: float


def sine_tracking(
    spring_number: int = 3,
    params: PlantParameters | None = None,
    *,
    leg_held: bool,
    cycles: int = 2,
    settle_s: float = 2.0,
    rate_hz: float = PUBLISHED_LOOP_RATE_HZ,
    rpm_per_unit: float = 1.0,
    patient: Patient | None = None,
) -> TrackingResult:
    """CEP 2015 Fig. 19 on the simulator: 6 N m, 0.1 Hz sine; rms of desired - measured torque.

    Held: the knee cannot move (Fig. 19a). Moving: the subject sits, thigh horizontal, relaxed,
    and the torque swings the shank about its hanging position (Fig. 19b).
    """
    if cycles < 1:
        raise ConfigurationError(f"cycles={cycles}: must be >= 1")
    plant = (params or default_parameters()).with_spring(spring_number)
    if leg_held:
        orthosis = SimulatedOrthosis(plant, patient or HeldPatient(), knee_angle_rad=0.0)
    else:
        orthosis = SimulatedOrthosis(
            plant,
            patient or CompliantPatient(),
            knee_angle_rad=THIGH_SEATED_RAD,
            thigh_angle_rad=THIGH_SEATED_RAD,
        )
    clock = SimulatedClock()
    loop = PublishedTorqueLoop(
        orthosis,
        sine_reference(),
        clock,
        spring_number=spring_number,
        rate_hz=rate_hz,
        rpm_per_unit=rpm_per_unit,
    )
    duration = settle_s + cycles / SINE_FREQUENCY_HZ
    run_lockstep(loop, orthosis, rate_hz, duration, clock)
    skip = round(settle_s * rate_hz)
    err = np.asarray(loop.desired[skip:]) - np.asarray(loop.measured[skip:])
    knee = np.asarray(loop.knee[skip:])
    return TrackingResult(
        spring_number, leg_held, float(np.sqrt(np.mean(err * err))), float(knee.max() - knee.min()), duration
    )
