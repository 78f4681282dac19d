"""Controller design report (CEP 2015 sec. 4.3): gamma, S and KS against the weights, the
synthesised K(s) against the published one (ICAR eq. 14), and the discrete margins at the loop rate
(controller.control.hinf and controller.control.design_check)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.control.design_check import DesignCheck, LoopPlant, check_loop
from controller.control.hinf import (
    compare_with_published,
    controller_response,
    synthesise,
)
from controller.control.published import (
    PUBLISHED_GAMMA,
    PUBLISHED_LOOP_RATE_HZ,
    MixedSensitivityWeights,
    actuator_model,
    fixed_load_plant,
)
from controller.control.torque import HinfSource, HinfTorqueController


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
    return DesignReport(
        spring_number=spring_number,
        gamma=design.gamma,
        published_gamma=PUBLISHED_GAMMA,
        peak_we_s=float(np.max(np.abs(we * sens))),
        peak_wu_ks=float(np.max(np.abs(wu * k * sens))),
        max_k_difference_db=comparison.max_abs_magnitude_difference_db,
        synthesised=checks[HinfSource.SYNTHESISED],
        published=checks[HinfSource.PUBLISHED],
        loop_rate_hz=loop_rate_hz,
    )
