"""The papers' torque experiments, run on the simulated orthosis through the one lockstep path.

- Torque bandwidth (CEP 2015 sec. 4.3.1, Fig. 14): desired torque a chirp of 5 N m, 0 -> 20 -> 0 Hz
  in 20 s, repeated 4 times; H1 = S_xy / S_xx (Maia & Silva 1997) and the -3 dB bandwidth from
  controller.identify.frf.
- Torque tracking (CEP 2015 sec. 5.1, Fig. 19): a 6 N m, 0.1 Hz sine, rms of the torque error, with
  the leg held still (Fig. 19a) or with a compliant seated leg that the torque moves (Fig. 19b).

Both are the controller's torque-tracking mode with its own generators (ChirpTorque, SineTorque)
on the controller's ControlChain (controller.identify.lockstep_dut.LockstepDut), with the published
K(s) of ICAR eq. 14 at 200 Hz and the torque estimate of CEP 2015 sec. 4.1. The wiring of K's output
to the EPOS set-point is a parameter: the paper's figures are reproduced with K's output given to
the drive as rpm (VelocityCommandScaling.NUMERIC_RPM), see docs/plant-calibration.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from controller.control.hinf_store import StoredHinfController
from controller.control.published import PUBLISHED_LOOP_RATE_HZ
from controller.control.sensing import SpringCalibration
from controller.control.torque import HinfSource, HinfTorqueController, VelocityCommandScaling
from controller.control.torque_signals import ChirpTorque, SineTorque, TorqueSignal
from controller.errors import ConfigurationError
from controller.identify.dut import DutSample, HeldKnee, TrackedSignal, run_for
from controller.identify.frf import BandwidthEstimate, FrequencyResponse, measure_bandwidth
from controller.identify.lockstep_dut import LockstepDut, LockstepOptions
from controller.plant.leg import THIGH_SEATED_RAD
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import PlantParameters, default_parameters
from controller.plant.patient import CompliantPatient, HeldPatient, Patient

FloatArray = npt.NDArray[np.float64]

#: CEP 2015 sec. 4.3.1 chirp.
CHIRP_AMPLITUDE_NM = 5.0
CHIRP_MAX_HZ = 20.0
CHIRP_SWEEP_S = 20.0  # 0 -> 20 -> 0 Hz
CHIRP_REPEATS = 4
#: CEP 2015 sec. 5.1 sine.
SINE_AMPLITUDE_NM = 6.0
SINE_FREQUENCY_HZ = 0.1
#: Where the torque FRF's low-frequency gain is read.
REFERENCE_BAND_HZ = (0.5, 1.0)


def _dut(
    spring_number: int,
    orthosis: SimulatedOrthosis,
    rate_hz: float,
    scaling: VelocityCommandScaling,
    calibration: SpringCalibration | None = None,
    source: HinfSource = HinfSource.PUBLISHED,
    stored: StoredHinfController | None = None,
) -> LockstepDut:
    controller = HinfTorqueController(
        1.0 / rate_hz, source=source, spring_number=spring_number, scaling=scaling, stored=stored
    )
    return LockstepDut(
        LockstepOptions(spring_number=spring_number, loop_rate_hz=rate_hz),
        torque_controller=controller,
        calibration=calibration,
        orthosis=orthosis,
    )


def _plant(params: PlantParameters | None, spring_number: int) -> PlantParameters:
    """`params` with spring `spring_number` fitted; a spring of that number already fitted (say,
    with its backlash changed) is kept."""
    plant = params or default_parameters()
    return plant if plant.spring.number == spring_number else plant.with_spring(spring_number)


def _track(dut: LockstepDut, signal: TorqueSignal, duration_s: float) -> list[DutSample]:
    dut.apply(TrackedSignal(signal))
    return run_for(dut, duration_s)


@dataclass(frozen=True, slots=True)
class BandwidthResult:
    spring_number: int
    bandwidth_hz: float
    frequencies_hz: FloatArray
    h1: npt.NDArray[np.complex128]
    coherence: FloatArray
    duration_s: float
    estimate: BandwidthEstimate
    frf: FrequencyResponse


def chirp_bandwidth(
    spring_number: int,
    params: PlantParameters | None = None,
    *,
    repeats: int = CHIRP_REPEATS,
    sweep_s: float = CHIRP_SWEEP_S,
    amplitude_nm: float = CHIRP_AMPLITUDE_NM,
    rate_hz: float = PUBLISHED_LOOP_RATE_HZ,
    scaling: VelocityCommandScaling = VelocityCommandScaling.NUMERIC_RPM,
    use_true_torque: bool = False,
    stored_controller: StoredHinfController | None = None,
) -> BandwidthResult:
    """CEP 2015 Fig. 14 on the simulator: leg held still, chirp on the desired torque, H1, -3 dB.

    `stored_controller`: a synthesised K(s) to run instead of the published one.
    """
    if repeats < 1:
        raise ConfigurationError(f"repeats={repeats}: must be >= 1")
    plant = _plant(params, spring_number)
    source = HinfSource.PUBLISHED if stored_controller is None else HinfSource.SYNTHESISED
    orthosis = SimulatedOrthosis(plant, HeldPatient(), knee_angle_rad=0.0)
    dut = _dut(spring_number, orthosis, rate_hz, scaling, source=source, stored=stored_controller)
    dut.set_fixture(HeldKnee())
    chirp = ChirpTorque(amplitude_nm, 0.0, CHIRP_MAX_HZ, sweep_s, repeats)
    duration = repeats * sweep_s
    samples = _track(dut, chirp, duration)
    x = np.array([s.desired_torque_nm for s in samples])
    y = np.array(
        [
            (s.reference_torque_nm if s.reference_torque_nm is not None else np.nan)
            if use_true_torque
            else s.measured_torque_nm
            for s in samples
        ]
    )
    # The chirp spends under a second below 1 Hz per sweep: the low-frequency gain is read over
    # 0.5-1 Hz, where the static gain of the loop (exactly 1: the plant integrates) still holds.
    frf, bw = measure_bandwidth(
        x, y, rate_hz, repetitions=repeats, max_hz=CHIRP_MAX_HZ, reference_band_hz=REFERENCE_BAND_HZ
    )
    return BandwidthResult(
        spring_number, bw.bandwidth_hz, frf.frequency_hz, frf.h1, frf.coherence, duration, bw, frf
    )


@dataclass(frozen=True, slots=True)
class TrackingResult:
    """The rms error is the paper's figure: desired minus the filtered estimate the loop tracks.

    Two variants of the measurement are kept to show how much the figure depends on which torque
    signal it is taken on (docs/plant-calibration.md): the same estimate before its 50 Hz
    Butterworth, and the spring's true torque (the simulator's ground truth at the same SYNC).
    """

    spring_number: int
    leg_held: bool
    rms_error_nm: float
    knee_range_rad: float
    duration_s: float
    t_s: FloatArray
    desired_torque_nm: FloatArray
    measured_torque_nm: FloatArray
    knee_angle_rad: FloatArray
    unfiltered_torque_nm: FloatArray  # the estimate before the Butterworth, each tick
    rms_error_unfiltered_nm: float  # desired - the estimate before the Butterworth (same tick)
    rms_error_true_torque_nm: float  # desired - the spring torque at the SYNC the feedback is from


def sine_tracking(
    spring_number: int = 3,
    params: PlantParameters | None = None,
    *,
    leg_held: bool,
    cycles: int = 2,
    settle_s: float = 2.0,
    rate_hz: float = PUBLISHED_LOOP_RATE_HZ,
    scaling: VelocityCommandScaling = VelocityCommandScaling.NUMERIC_RPM,
    patient: Patient | None = None,
    calibration: SpringCalibration | None = None,
    hinf_source: HinfSource = HinfSource.PUBLISHED,
    stored_controller: StoredHinfController | None = None,
) -> TrackingResult:
    """CEP 2015 Fig. 19 on the simulator: 6 N m, 0.1 Hz sine; rms of desired - measured torque.

    Held: the knee cannot move (Fig. 19a). Moving: the subject sits, thigh horizontal, relaxed,
    and the torque swings the shank about its hanging position (Fig. 19b). `calibration` is the
    controller's spring calibration (default: CEP 2015 Table 2 with the paper's backlash
    compensation), given only to take the error apart (docs/plant-calibration.md). `hinf_source`
    chooses the published K or the controller's synthesised one (hinf_design.json), or
    `stored_controller` if given.
    """
    if cycles < 1:
        raise ConfigurationError(f"cycles={cycles}: must be >= 1")
    plant = _plant(params, spring_number)
    if leg_held:
        orthosis = SimulatedOrthosis(plant, patient or HeldPatient(), knee_angle_rad=0.0)
    else:
        orthosis = SimulatedOrthosis(
            plant,
            patient or CompliantPatient(),
            knee_angle_rad=THIGH_SEATED_RAD,
            thigh_angle_rad=THIGH_SEATED_RAD,
        )
    if stored_controller is not None:
        hinf_source = HinfSource.SYNTHESISED
    dut = _dut(spring_number, orthosis, rate_hz, scaling, calibration, hinf_source, stored_controller)
    duration = settle_s + cycles / SINE_FREQUENCY_HZ
    dut.apply(TrackedSignal(SineTorque(SINE_AMPLITUDE_NM, SINE_FREQUENCY_HZ)))
    # identify.dut.run_for, with the unfiltered estimate and the true torque of each tick beside it.
    samples: list[DutSample] = []
    unfiltered: list[float] = []
    true_torque: list[float] = []
    for _ in range(round(duration * rate_hz)):
        # The feedback of this tick is latched at the SYNC that opens it, before the physics step.
        true_torque.append(orthosis.true_spring_torque_nm)
        dut.step()
        samples.append(dut.read())
        last = dut.rig.last_output
        unfiltered.append(last.sensed.torque_raw_nm if last is not None else math.nan)
    t = np.array([s.t_s for s in samples])
    desired = np.array([s.desired_torque_nm for s in samples])
    measured = np.array([s.measured_torque_nm for s in samples])
    knee = np.array([s.knee_angle_rad for s in samples])
    raw = np.array(unfiltered)
    skip = round(settle_s * rate_hz)
    return TrackingResult(
        spring_number,
        leg_held,
        _rms(desired[skip:] - measured[skip:]),
        float(np.ptp(knee[skip:])),
        duration,
        t,
        desired,
        measured,
        knee,
        raw,
        _rms(desired[skip:] - raw[skip:]),
        _rms(desired[skip:] - np.array(true_torque)[skip:]),
    )


def _rms(x: FloatArray) -> float:
    return float(np.sqrt(np.mean(x * x)))
