"""The impedance experiments of CEP 2015 sec. 4.4 for `genu reproduce`: stiffness control (Table 5,
every spring and k_v) and damping control (Fig. 16, b_v 5 / 10 / 15), on the lockstep path.

The paper's operator moved the output shaft by hand; here the simulated drive imposes an up-down
chirp of knee angle. Each sweep is sized to its band: it starts low enough, and lasts long enough,
that the bins the figure is read from pass the coherence check (a stiffness reference at 0.05-0.15
Hz, where |k_v + b j w| is within 0.3 dB of k_v for k_v >= 10 and b <= 4 N m s/rad), and stops a few
times above the paper's bandwidth.

`per_spring_k` tests the reading of Table 5 in docs/plant-calibration.md: one controller per spring,
synthesised for its measured stiffness (reproduce_design.per_spring_design).
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.control.published import PUBLISHED_LOOP_RATE_HZ
from controller.control.torque import HinfSource, HinfTorqueController, TorqueController
from controller.identify.frequency_response import ImpedanceTest, ImposedChirpSpec, impedance_bandwidth
from controller.identify.frf import check_coherence
from controller.identify.lockstep_dut import LockstepDut, LockstepOptions
from controller.identify.reproduce_design import per_spring_design
from controller.identify.reproduce_rows import JobResult, Row
from controller.identify.signals import ChirpSpec
from controller.plant.parameters import PlantParameters

#: CEP 2015 Table 5: stiffness-control bandwidth (Hz) per spring and k_v (N m/rad).
PAPER_STIFFNESS_BANDWIDTH_HZ: dict[int, dict[float, float]] = {
    1: {10.0: 0.6, 30.0: 1.5, 60.0: 3.8},
    2: {10.0: 0.5, 30.0: 1.4, 60.0: 2.9},
    3: {10.0: 0.4, 30.0: 1.3, 60.0: 2.5},
}
#: CEP 2015 sec. 4.4.1: damping-control bandwidth about 3 Hz whatever b_v, and the rendered damping
#: about 3 N m s/rad above b_v (spring 3, Fig. 16).
PAPER_DAMPING_BANDWIDTH_HZ = 3.0
PAPER_INTRINSIC_DAMPING_NM_S_PER_RAD = 3.0
DAMPING_GAINS_NM_S_PER_RAD = (5.0, 10.0, 15.0)
STIFFNESS_GAINS_NM_PER_RAD = (10.0, 30.0, 60.0)


@dataclass(frozen=True, slots=True)
class SweepProtocol:
    """Imposed angle chirp and the band the low-frequency gain is read over."""

    start_hz: float
    stop_hz: float
    sweep_s: float
    repetitions: int
    amplitude_rad: float
    reference_band_hz: tuple[float, float]
    segment_s: float | None = None  # Welch segment; None: half a repetition

    def spec(self) -> ImposedChirpSpec:
        chirp = ChirpSpec(
            amplitude=1.0,
            start_hz=self.start_hz,
            stop_hz=self.stop_hz,
            sweep_s=self.sweep_s,
            repetitions=self.repetitions,
        )
        return ImposedChirpSpec(amplitude_rad=self.amplitude_rad, chirp=chirp)


#: Stiffness: an 80 s up-down sweep, twice; top 2 / 5 / 10 Hz for k_v 10 / 30 / 60.
STIFFNESS_PROTOCOL = {
    kv: SweepProtocol(0.02, top, 80.0, 2, 0.05, (0.05, 0.15))
    for kv, top in zip(STIFFNESS_GAINS_NM_PER_RAD, (2.0, 5.0, 10.0), strict=True)
}
#: Damping: the velocity of an angle chirp is small at low frequency, so the gain is read over
#: 0.5-1 Hz; 0.2 -> 8 Hz. 10 s segments: in the half-repetition (40 s) segments, the only ones that
#: hold 0.5-1 Hz at full weight are centred on the bottom turnaround, where the down and the up pass
#: of a frequency f interfere and cancel at (f - f_0)^2 / r = n - 1/4 (r the sweep rate, 0.195 Hz/s:
#: 0.58, 0.78, 1.05 Hz); a 10 s segment holds one pass, so those nulls no longer empty the band.
DAMPING_PROTOCOL = SweepProtocol(0.2, 8.0, 80.0, 2, 0.05, (0.5, 1.0), segment_s=10.0)


def _dut(spring_number: int, params: PlantParameters | None, per_spring_k: bool) -> LockstepDut:
    controller: TorqueController | None = None
    if per_spring_k:
        controller = HinfTorqueController(
            1.0 / PUBLISHED_LOOP_RATE_HZ,
            source=HinfSource.SYNTHESISED,
            spring_number=spring_number,
            stored=per_spring_design(spring_number),
        )
    plant = params.with_spring(spring_number) if params is not None else None
    return LockstepDut(
        LockstepOptions(spring_number=spring_number), params=plant, torque_controller=controller
    )


def _coherence_note(ok: bool, warnings: tuple[str, ...]) -> str:
    return "coherence ok" if ok else "COHERENCE TOO LOW: " + "; ".join(warnings)


def stiffness_job(
    spring_number: int, kv: float, params: PlantParameters | None = None, per_spring_k: bool = False
) -> JobResult:
    """Table 5, one spring and one k_v."""
    protocol = STIFFNESS_PROTOCOL[kv]
    run = impedance_bandwidth(
        _dut(spring_number, params, per_spring_k),
        ImpedanceTest.STIFFNESS,
        kv,
        protocol.spec(),
        reference_band_hz=protocol.reference_band_hz,
        segment_s=protocol.segment_s,
    )
    bw = run.bandwidth
    k_note = ", K_i per spring" if per_spring_k else ""
    row = Row(
        f"stiffness control bandwidth, spring {spring_number}, k_v = {kv:.0f} N m/rad{k_note}",
        "CEP 2015 Table 5",
        PAPER_STIFFNESS_BANDWIDTH_HZ[spring_number][kv],
        bw.bandwidth_hz,
        "Hz",
        f"|T_k| at {protocol.reference_band_hz[0]:g}-{protocol.reference_band_hz[1]:g} Hz "
        f"{bw.reference_gain:.1f} N m/rad; " + _coherence_note(bw.coherence_ok, bw.warnings),
        bw.coherence_ok,
        hypothesis=per_spring_k,
    )
    return JobResult((row,))


def damping_job(bv: float, params: PlantParameters | None = None, per_spring_k: bool = False) -> JobResult:
    """Fig. 16, spring 3, one b_v: the bandwidth and the rendered damping above b_v."""
    protocol = DAMPING_PROTOCOL
    k_note = ", K_3 synthesised for k_s 105" if per_spring_k else ""
    run = impedance_bandwidth(
        _dut(3, params, per_spring_k),
        ImpedanceTest.DAMPING,
        bv,
        protocol.spec(),
        reference_band_hz=protocol.reference_band_hz,
        segment_s=protocol.segment_s,
    )
    bw = run.bandwidth
    coherence = _coherence_note(bw.coherence_ok, bw.warnings)
    # The rendered damping is read over the reference band alone: its verdict is that band's, while
    # the bandwidth's covers everything up to the crossing, which the drive's current limit sets
    # (without the limit |T_b| stays within 3 dB up to 8 Hz).
    damping_check = check_coherence(run.frf, protocol.reference_band_hz)
    damping_coherence = _coherence_note(
        damping_check.ok, () if not damping_check.low_bands_hz else (damping_check.describe(),)
    )
    rows = (
        Row(
            f"damping control bandwidth, spring 3, b_v = {bv:.0f} N m s/rad{k_note}",
            "CEP 2015 Fig. 16 / sec. 4.4.1",
            PAPER_DAMPING_BANDWIDTH_HZ,
            bw.bandwidth_hz,
            "Hz",
            coherence,
            bw.coherence_ok,
            hypothesis=per_spring_k,
        ),
        Row(
            f"rendered damping minus b_v (intrinsic damping), spring 3, b_v = {bv:.0f}{k_note}",
            "CEP 2015 sec. 4.4.1",
            PAPER_INTRINSIC_DAMPING_NM_S_PER_RAD,
            bw.reference_gain - bv,
            "N m s/rad",
            f"|T_b| over {protocol.reference_band_hz[0]:g}-{protocol.reference_band_hz[1]:g} Hz; "
            + damping_coherence,
            damping_check.ok,
            hypothesis=per_spring_k,
        ),
    )
    f = run.frf
    return JobResult(
        rows,
        {
            f"damping_frf_bv{bv:.0f}{'_per_spring_k' if per_spring_k else ''}": {
                "f": f.frequency_hz,
                "h1": f.h1,
                "h2": f.h2,
                "coherence": f.coherence,
            }
        },
    )
