"""The H-infinity design figures for `genu reproduce`: gamma under both papers' W_u conventions, and
the synthesised K(s) against the published one (ICAR eq. 14) from 0.01 Hz.

Two syntheses are compared. The controller's own (hinf.py defaults: spring 3's model stiffness,
the eq. 14 integrator shifted to -0.01 rad/s) and one with the integrator shifted to the W_e corner
w_s e_s = 0.72 rad/s and k_s = 150 N m/rad (spring 1's finite-element value, CEP 2015 Table 2): the
published K has a pole at -0.70 and a zero at -0.84 rad/s, where the controller's design has its
zero at -0.01, and that is the whole low-frequency difference (docs/plant-calibration.md).
"""

from __future__ import annotations

from functools import lru_cache

from controller.control.hinf import compare_with_published, synthesise
from controller.control.hinf_store import StoredHinfController
from controller.control.published import PUBLISHED_GAMMA, MixedSensitivityWeights, WuConvention
from controller.control.published import spring as spring_data
from controller.identify.reproduce_rows import JobResult, Row

#: Where K_synth / K_published is printed: the band of the Fig. 19 test (0.1 Hz) and below it.
K_COMPARISON_HZ = (0.01, 0.1, 1.0, 10.0)
#: The W_e low-frequency corner w_s e_s (CEP 2015 Table 4): the integrator shift that matches.
_W = MixedSensitivityWeights()
W_E_CORNER_RAD_PER_S = _W.ws_rad_per_s * _W.es
FEM_STIFFNESS_SPRING_1 = spring_data(1).stiffness_fem_nm_per_rad


@lru_cache(maxsize=3)
def per_spring_design(spring_number: int) -> StoredHinfController:
    """K_i(s): Table 4 synthesis for spring i's model stiffness (CEP 2015 Table 2: 84 / 94 / 105),
    the integrator shifted to the W_e corner: the reading "one controller per spring" of
    docs/plant-calibration.md. For spring 3 it is 1.7-2.6 dB above ICAR eq. 14 from 0.01 to 10 Hz."""
    ks = spring_data(spring_number).stiffness_model_nm_per_rad
    return synthesise(ks, integrator_shift_rad_per_s=W_E_CORNER_RAD_PER_S).controller


def gamma_rows() -> tuple[Row, ...]:
    ks = spring_data(3).stiffness_model_nm_per_rad
    rows = []
    for convention, form in (
        (WuConvention.CEP, "(1/M_u)(s + w_u)/(s + w_u/e_u)"),
        (WuConvention.ICAR, "(s + w_bc)/(M_u (e_1 s + w_bc))"),
    ):
        design = synthesise(ks, wu_convention=convention)
        rows.append(
            Row(
                f"H-infinity gamma, spring 3, W_u of {convention.name} ({form})",
                "CEP 2015 sec. 4.3",
                PUBLISHED_GAMMA,
                design.gamma,
                "",
                "python-control mixsyn + slycot, Table 4 weights",
            )
        )
    return tuple(rows)


def k_rows(
    label: str, stiffness_nm_per_rad: float, shift_rad_per_s: float, *, hypothesis: bool = False
) -> tuple[Row, ...]:
    design = synthesise(stiffness_nm_per_rad, integrator_shift_rad_per_s=shift_rad_per_s)
    cmp = compare_with_published(design.controller, K_COMPARISON_HZ)
    return tuple(
        Row(
            f"gain of K_synth / K_published at {f:g} Hz, {label}",
            "ICAR eq. 14",
            1.0,
            float(10.0 ** (db / 20.0)),
            "",
            f"{db:+.1f} dB, {ph:+.0f} deg",
            hypothesis=hypothesis,
        )
        for f, db, ph in zip(cmp.freqs_hz, cmp.magnitude_difference_db, cmp.phase_difference_deg, strict=True)
    )


def design_job() -> JobResult:
    ks3 = spring_data(3).stiffness_model_nm_per_rad
    rows = (
        *gamma_rows(),
        *k_rows(f"the controller's design (k_s {ks3:g}, integrator at -0.01 rad/s)", ks3, 0.01),
        *k_rows(
            f"k_s {FEM_STIFFNESS_SPRING_1:g}, integrator at the W_e corner -{W_E_CORNER_RAD_PER_S:.2f} rad/s",
            FEM_STIFFNESS_SPRING_1,
            W_E_CORNER_RAD_PER_S,
            hypothesis=True,
        ),
    )
    return JobResult(rows)
