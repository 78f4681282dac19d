"""Frequency-response procedures on a device under test (CEP 2015 sec. 4.3.1 and 4.4).

- Torque bandwidth: knee clamped, the desired torque a repeated up-down chirp (default the paper's
  5 N m, 0 -> 20 -> 0 Hz in 20 s, four times), H1 / H2 / coherence from desired to measured torque.
- Damping control T_b = tau_l / dtheta_l (k_v = 0) and stiffness control T_k = tau_l / theta_l
  (b_v = 0): the output shaft is moved by an imposed oscillation (a person in the paper, the
  simulated patient here), a chirp of knee angle about a mid-range posture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from controller.contract.limits import LIMITS
from controller.contract.motion import DEFAULT_APPROACH_S, AngleChirpMotion
from controller.errors import ConfigurationError
from controller.identify.dut import DesiredTorque, DeviceUnderTest, HeldKnee, Impedance, ImposedKneeMotion
from controller.identify.frf import BandwidthEstimate, FrequencyResponse, measure_bandwidth
from controller.identify.progress import ProgressCallback, no_progress
from controller.identify.signals import ChirpSpec

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class FrfRun:
    """Records and estimates of one frequency-response test."""

    name: str
    t_s: FloatArray
    excitation: FloatArray  # FRF input
    response: FloatArray  # FRF output
    frf: FrequencyResponse
    bandwidth: BandwidthEstimate


def _progress_every(progress: ProgressCallback, total: int, label: str) -> list[int]:
    return [round(total * k / 10) for k in range(1, 11)]


def torque_bandwidth(
    dut: DeviceUnderTest,
    chirp: ChirpSpec | None = None,
    *,
    progress: ProgressCallback = no_progress,
) -> FrfRun:
    """CEP 2015 Fig. 14: closed-loop torque FRF with the knee clamped, -3 dB bandwidth."""
    chirp = chirp or ChirpSpec()
    x = chirp.samples(dut.loop_rate_hz)
    progress(0.0, "torque FRF: clamp the knee")
    dut.set_fixture(HeldKnee())
    desired = np.empty(x.size)
    measured = np.empty(x.size)
    t = np.empty(x.size)
    marks = set(_progress_every(progress, x.size, "torque FRF"))
    for k, value in enumerate(x):
        dut.apply(DesiredTorque(float(value)))
        dut.step()
        s = dut.read()
        desired[k], measured[k], t[k] = s.desired_torque_nm, s.measured_torque_nm, s.t_s
        if k + 1 in marks:
            progress(
                (k + 1) / x.size * 0.95,
                f"torque FRF: {(k + 1) / dut.loop_rate_hz:.0f} of {chirp.duration_s:.0f} s",
            )
    dut.apply(DesiredTorque(0.0))
    frf, bw = measure_bandwidth(
        desired, measured, dut.loop_rate_hz, repetitions=chirp.repetitions, max_hz=chirp.stop_hz
    )
    progress(1.0, f"torque FRF: bandwidth {bw.bandwidth_hz:.2f} Hz (± {bw.uncertainty_hz:.2f})")
    return FrfRun("torque", t, desired, measured, frf, bw)


class ImpedanceTest(StrEnum):
    DAMPING = "damping"  # T_b = tau / dtheta, k_v = 0 (CEP 2015 sec. 4.4.1)
    STIFFNESS = "stiffness"  # T_k = tau / theta, b_v = 0 (CEP 2015 sec. 4.4.2)


# Velocity is small at low frequency for an angle chirp: the damping reference sits higher.
_DEFAULT_REFERENCE_BAND_HZ = {ImpedanceTest.DAMPING: (0.5, 1.0), ImpedanceTest.STIFFNESS: (0.0, 0.3)}


@dataclass(frozen=True, slots=True)
class ImposedChirpSpec:
    """Imposed knee oscillation: a chirp of angle about `centre_rad`."""

    amplitude_rad: float = 0.05
    centre_rad: float = 0.5
    chirp: ChirpSpec = field(
        default_factory=lambda: ChirpSpec(amplitude=1.0, stop_hz=8.0, sweep_s=40.0, repetitions=2)
    )

    def motion(self) -> AngleChirpMotion:
        """The imposed motion: the chirp's phase, this amplitude of angle, after a 2 s approach."""
        c = self.chirp
        return AngleChirpMotion(
            centre_rad=self.centre_rad,
            amplitude_rad=self.amplitude_rad,
            start_hz=c.start_hz,
            stop_hz=c.stop_hz,
            sweep_s=c.sweep_s,
            repetitions=c.repetitions,
            approach_s=DEFAULT_APPROACH_S,
        )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.amplitude_rad) and 0.0 < self.amplitude_rad <= 0.3):
            raise ConfigurationError(f"amplitude_rad={self.amplitude_rad}: must lie in (0, 0.3] rad")
        if not (math.isfinite(self.centre_rad) and 0.2 <= self.centre_rad <= 1.5):
            raise ConfigurationError(f"centre_rad={self.centre_rad}: must lie in [0.2, 1.5] rad")


def impedance_bandwidth(
    dut: DeviceUnderTest,
    test: ImpedanceTest,
    gain: float,
    spec: ImposedChirpSpec | None = None,
    *,
    reference_band_hz: tuple[float, float] | None = None,
    segment_s: float | None = None,
    progress: ProgressCallback = no_progress,
) -> FrfRun:
    """CEP 2015 Fig. 16 / 17, Table 5: rendered damping or stiffness against an imposed motion.

    The bandwidth is where |T| leaves ± 3 dB of its low-frequency value, read over
    `reference_band_hz` (default 0.5-1 Hz for damping, up to 0.3 Hz for stiffness); the coherence is
    checked from the bottom of that band up to the crossing. `segment_s` is the Welch segment
    (default half a repetition, `frf.measure_bandwidth`).
    """
    spec = spec or ImposedChirpSpec()
    if not LIMITS.characterization_gain.holds(gain):
        raise ConfigurationError(f"gain={gain}: must lie in (0, {LIMITS.characterization_gain.high:g}]")
    rate = dut.loop_rate_hz
    spec.chirp.check_sampling(rate)
    motion = spec.motion()
    centre = spec.centre_rad

    progress(0.0, f"{test.value} FRF: the output is moved by an imposed oscillation")
    stiffness, damping = (gain, 0.0) if test is ImpedanceTest.STIFFNESS else (0.0, gain)
    dut.set_fixture(ImposedKneeMotion(motion, "chirp of knee angle"))
    # The drive takes the knee to the centre posture first; only the oscillation is analysed.
    lead = round(motion.approach_s * rate)
    n = lead + round(motion.duration_s * rate)
    angle = np.empty(n)
    torque = np.empty(n)
    t = np.empty(n)
    marks = set(_progress_every(progress, n, test.value))
    law = Impedance(stiffness, damping, reference_angle_rad=centre)
    for k in range(n):
        # Transparent (zero torque) while the knee is taken to the centre posture, so that the
        # approach does not load the spring; the impedance law about the centre from then on.
        dut.apply(law if k >= lead else DesiredTorque(0.0))
        dut.step()
        s = dut.read()
        angle[k], torque[k], t[k] = (
            s.knee_angle_rad,
            s.measured_torque_nm,
            s.t_s,
        )
        if k + 1 in marks:
            progress((k + 1) / n * 0.95, f"{test.value} FRF: {(k + 1) / rate:.0f} s")
    dut.apply(DesiredTorque(0.0))
    keep = slice(lead, n)
    # T_b is read against the derivative of the angle record (frf.against_derivative): the encoder's
    # differentiated velocity carries one count per tick of noise, which the angle does not.
    excitation = (angle - centre)[keep]
    response = torque[keep]
    frf, bw = measure_bandwidth(
        excitation,
        response,
        rate,
        repetitions=spec.chirp.repetitions,
        segment_s=segment_s,
        max_hz=spec.chirp.stop_hz,
        reference_band_hz=reference_band_hz or _DEFAULT_REFERENCE_BAND_HZ[test],
        either_direction=True,
        coherence_from_reference=True,
        of_derivative=test is ImpedanceTest.DAMPING,
    )
    progress(
        1.0,
        f"{test.value} FRF: bandwidth {bw.bandwidth_hz:.2f} Hz, |T| at low frequency {bw.reference_gain:.1f}",
    )
    return FrfRun(test.value, t[keep], excitation, response, frf, bw)
