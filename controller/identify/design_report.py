"""Controller design report (CEP 2015 sec. 4.3): gamma, S and KS against the weights, the
synthesised K(s) against the published one (ICAR eq. 14), and the discrete margins at the loop rate
(controller.control.hinf and controller.control.design_check), as text and as matplotlib PNGs.

The plotted discrete open loop is built again with python-control from the same parts the design
check uses (K(z) of the running controller, one sample of delay, the ZOH plant in rad/s, the 50 Hz
Butterworth on the measured torque); its margins are checked against the design check's in tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import control as ct
import numpy as np
import numpy.typing as npt

from controller.control.design_check import DesignCheck, LoopPlant, check_loop
from controller.control.drive_units import RAD_PER_S_PER_RPM
from controller.control.filters import Biquad
from controller.control.hinf import (
    compare_with_published,
    controller_response,
    published_response,
    synthesise,
)
from controller.control.published import (
    PUBLISHED_GAMMA,
    PUBLISHED_LOOP_RATE_HZ,
    TORQUE_FILTER_CUTOFF_HZ,
    MixedSensitivityWeights,
    actuator_model,
    fixed_load_plant,
)
from controller.control.statespace import DiscreteStateSpace
from controller.control.torque import HinfSource, HinfTorqueController
from controller.control.velocity_quantisation import torque_ripple_rms_nm
from controller.device.epos_objects import MOTOR_COUNTS_PER_REV, VELOCITY_SAMPLE_S, velocity_step_rpm

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]


@dataclass(frozen=True, slots=True)
class DiscreteLoop:
    """Open loop L(e^jwT) of the sampled torque loop and its margins (python-control)."""

    frequency_hz: FloatArray
    response: ComplexArray
    gain_margin_db: float
    phase_margin_deg: float
    crossover_hz: float


def discrete_open_loop(
    controller: DiscreteStateSpace, plant: LoopPlant, frequency_hz: FloatArray
) -> DiscreteLoop:
    """K(z) z^-1 P_zoh(z) F(z), as in controller.control.design_check.check_loop (CEP 2015 eq. 14)."""
    dt = controller.dt_s
    num, den = plant.transfer_function()
    p = ct.c2d(ct.tf(num, den), dt, method="zoh")
    k = ct.ss(
        np.array(controller.A), np.array(controller.B), np.array(controller.C), np.array(controller.D), dt
    )
    (b0, b1, b2), (_, a1, a2) = Biquad.butterworth_lowpass(TORQUE_FILTER_CUTOFF_HZ, 1.0 / dt).coefficients
    loop = ct.tf(k) * ct.tf([1.0], [1.0, 0.0], dt) * p * ct.tf([b0, b1, b2], [1.0, a1, a2], dt)
    f = np.asarray(frequency_hz, dtype=np.float64)
    response = np.asarray(loop(np.exp(1j * 2.0 * np.pi * f * dt)), dtype=np.complex128).reshape(-1)
    gm, pm, _, wpc = ct.margin(loop)
    gm_db = float(20.0 * np.log10(gm)) if np.isfinite(gm) and gm > 0 else float("inf")
    return DiscreteLoop(f, response, gm_db, float(pm), float(wpc) / (2.0 * np.pi))


@dataclass(frozen=True, slots=True)
class DesignReport:
    spring_number: int
    gamma: float
    published_gamma: float
    peak_we_s: float  # max |W_e S| on the eq. 14 plant (<= gamma when the design holds)
    peak_wu_ks: float  # max |W_u K S|
    max_k_difference_db: float  # synthesised vs published K over 0.1-100 Hz
    synthesised: DesignCheck
    published: DesignCheck
    loop_rate_hz: float
    # Curves for the plots (continuous design frequencies, then the sampled loop's).
    frequency_hz: FloatArray = field(default_factory=lambda: np.zeros(0), repr=False)
    sensitivity: ComplexArray = field(default_factory=lambda: np.zeros(0, complex), repr=False)  # S
    control_sensitivity: ComplexArray = field(default_factory=lambda: np.zeros(0, complex), repr=False)  # KS
    we: ComplexArray = field(default_factory=lambda: np.zeros(0, complex), repr=False)
    wu: ComplexArray = field(default_factory=lambda: np.zeros(0, complex), repr=False)
    k_synthesised: ComplexArray = field(default_factory=lambda: np.zeros(0, complex), repr=False)
    k_published: ComplexArray = field(default_factory=lambda: np.zeros(0, complex), repr=False)
    loops: tuple[DiscreteLoop, ...] = ()  # synthesised, published
    #: The synthesised K with the EPOS's velocity as it measures it without 0x2008 bit 3 (averaged
    #: over 1 ms, quantised to 1 qc/ms), and the spring torque ripple the quantisation causes.
    synthesised_averaged_velocity: DesignCheck | None = None
    velocity_step_rpm: float = math.nan
    quantisation_ripple_rms_nm: float = math.nan

    def _velocity_lines(self, margins: Any) -> list[str]:
        averaged = self.synthesised_averaged_velocity
        if averaged is None:
            return []
        return [
            "with the drive's velocity as the EPOS measures it without 0x2008 bit 3 (1 ms count difference):",
            margins("synthesised K, velocity averaged over 1 ms", averaged)
            + ("" if averaged.stable else f" ({averaged.reason})"),
            f"  quantisation {self.velocity_step_rpm:.2f} rpm: spring torque ripple "
            f"{self.quantisation_ripple_rms_nm:.4f} N m rms (torque loop open)",
        ]

    def text(self) -> str:
        def margins(name: str, c: DesignCheck) -> str:
            return (
                f"  {name}: stable {c.stable}, gain margin {c.gain_margin_db:.1f} dB, phase margin "
                f"{c.phase_margin_deg:.1f} deg, crossover {c.crossover_hz:.2f} Hz, "
                f"bandwidth {c.bandwidth_hz:.2f} Hz"
            )

        return "\n".join(
            [
                f"H-infinity design, spring {self.spring_number} (CEP 2015 Table 4 weights)",
                f"  gamma {self.gamma:.4f} (paper {self.published_gamma})",
                f"  max |W_e S| {self.peak_we_s:.4f}, max |W_u K S| {self.peak_wu_ks:.4f}",
                f"  synthesised vs published K(s), 0.1-100 Hz: max {self.max_k_difference_db:.1f} dB apart",
                f"discrete loop at {self.loop_rate_hz:.0f} Hz, one sample of delay, 50 Hz Butterworth:",
                margins("synthesised K", self.synthesised),
                margins("published K", self.published),
                *self._velocity_lines(margins),
            ]
        )


def design_report(spring_number: int, loop_rate_hz: float = PUBLISHED_LOOP_RATE_HZ) -> DesignReport:
    model = actuator_model(spring_number)
    design = synthesise(model.stiffness_nm_per_rad)
    f = np.logspace(-1, 3, 400)
    s = 1j * 2 * np.pi * f
    num, den = fixed_load_plant(model.stiffness_nm_per_rad)
    g = np.polyval(num, s) / np.polyval(den, s)
    k = controller_response(design.controller, f)
    sens = 1.0 / (1.0 + g * k)
    w = MixedSensitivityWeights()
    we = np.polyval(w.we()[0], s) / np.polyval(w.we()[1], s)
    wu = np.polyval(w.wu()[0], s) / np.polyval(w.wu()[1], s)
    band = (f >= 0.1) & (f <= 100.0)
    comparison = compare_with_published(design.controller, f[band])
    dt = 1.0 / loop_rate_hz
    plant = LoopPlant(model)
    checks = {
        src: check_loop(
            HinfTorqueController(dt, source=src, spring_number=spring_number).feedback_model(), plant
        )
        for src in (HinfSource.SYNTHESISED, HinfSource.PUBLISHED)
    }
    f_loop = np.logspace(-1, np.log10(0.5 * loop_rate_hz * 0.999), 600)
    loops = tuple(
        discrete_open_loop(
            HinfTorqueController(dt, source=src, spring_number=spring_number).feedback_model(), plant, f_loop
        )
        for src in (HinfSource.SYNTHESISED, HinfSource.PUBLISHED)
    )
    averaged_plant = LoopPlant(model, velocity_average_s=VELOCITY_SAMPLE_S)
    averaged = check_loop(
        HinfTorqueController(dt, source=HinfSource.SYNTHESISED, spring_number=spring_number).feedback_model(),
        averaged_plant,
    )
    step = velocity_step_rpm(MOTOR_COUNTS_PER_REV)
    return DesignReport(
        synthesised_averaged_velocity=averaged,
        velocity_step_rpm=step,
        quantisation_ripple_rms_nm=torque_ripple_rms_nm(model, step * RAD_PER_S_PER_RPM, VELOCITY_SAMPLE_S),
        spring_number=spring_number,
        gamma=design.gamma,
        published_gamma=PUBLISHED_GAMMA,
        peak_we_s=float(np.max(np.abs(we * sens))),
        peak_wu_ks=float(np.max(np.abs(wu * k * sens))),
        max_k_difference_db=comparison.max_abs_magnitude_difference_db,
        synthesised=checks[HinfSource.SYNTHESISED],
        published=checks[HinfSource.PUBLISHED],
        loop_rate_hz=loop_rate_hz,
        frequency_hz=f,
        sensitivity=sens,
        control_sensitivity=k * sens,
        we=we,
        wu=wu,
        k_synthesised=k,
        k_published=published_response(f),
        loops=loops,
    )


def _db(h: ComplexArray) -> FloatArray:
    return np.asarray(20.0 * np.log10(np.maximum(np.abs(h), 1e-300)), dtype=np.float64)


def write_design_plots(report: DesignReport, out: Path) -> list[Path]:
    """design_weights (S, KS against gamma/|W|), design_k_bode (designed vs published K(s)) and
    design_discrete_margins (sampled open loop at the loop rate) as PNGs in `out`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    n = report.spring_number
    f = report.frequency_hz
    written: list[Path] = []

    fig, (ax_s, ax_ks) = plt.subplots(2, 1, sharex=True, figsize=(7, 7))
    ax_s.semilogx(f, _db(report.sensitivity), label="|S|")
    ax_s.semilogx(f, _db(report.gamma / report.we), "--", label="gamma / |W_e|")
    ax_s.set_ylabel("dB")
    ax_s.legend()
    ax_ks.semilogx(f, _db(report.control_sensitivity), label="|K S|")
    ax_ks.semilogx(f, _db(report.gamma / report.wu), "--", label="gamma / |W_u|")
    ax_ks.set_ylabel("dB")
    ax_ks.set_xlabel("frequency [Hz]")
    ax_ks.legend()
    fig.suptitle(f"spring {n}: mixed sensitivity, CEP 2015 Table 4 weights, gamma {report.gamma:.4f}")
    written.append(_save(fig, out / f"design_weights_spring{n}.png", plt))

    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(7, 7))
    for h, label in (
        (report.k_synthesised, "designed K(s)"),
        (report.k_published, "published K(s), ICAR eq. 14"),
    ):
        ax_m.semilogx(f, _db(h), label=label)
        ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(h))), label=label)
    ax_m.set_ylabel("magnitude [dB]")
    ax_m.legend()
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    fig.suptitle(f"spring {n}: H-infinity controller, designed vs published")
    written.append(_save(fig, out / f"design_k_bode_spring{n}.png", plt))

    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(7, 7))
    for loop, label in zip(report.loops, ("designed K", "published K"), strict=True):
        text = f"{label}: GM {loop.gain_margin_db:.1f} dB, PM {loop.phase_margin_deg:.1f} deg"
        (line,) = ax_m.semilogx(loop.frequency_hz, _db(loop.response), label=text)
        ax_p.semilogx(
            loop.frequency_hz, np.degrees(np.unwrap(np.angle(loop.response))), color=line.get_color()
        )
        if np.isfinite(loop.crossover_hz):
            ax_m.axvline(loop.crossover_hz, color=line.get_color(), ls=":", lw=0.8)
    ax_m.set_ylim(bottom=-80.0)  # |L| dives to -inf at Nyquist, where the ZOH plant has its zero
    ax_m.axhline(0.0, color="k", lw=0.6)
    ax_p.axhline(-180.0, color="k", lw=0.6)
    ax_m.set_ylabel("|L| [dB]")
    ax_m.legend()
    ax_p.set_ylabel("phase of L [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    fig.suptitle(
        f"spring {n}: sampled open loop at {report.loop_rate_hz:.0f} Hz "
        "(one sample of delay, 50 Hz Butterworth)"
    )
    written.append(_save(fig, out / f"design_discrete_margins_spring{n}.png", plt))
    return written


def _save(fig: object, path: Path, plt: object) -> Path:
    fig.savefig(path, dpi=90)  # type: ignore[attr-defined]
    plt.close(fig)  # type: ignore[attr-defined]
    return path
