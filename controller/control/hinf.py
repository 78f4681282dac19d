"""Mixed-sensitivity H-infinity synthesis of the torque controller (CEP 2015 sec. 4.3). Design time only.

Minimises || [W_e S ; W_u K S] ||_inf for the fixed-load plant G(s) of CEP 2015 eq. 14 with the
Table 4 weights (Skogestad & Postlethwaite mixed sensitivity), using python-control's `mixsyn`
(slycot sb10ad underneath).

Regularisation of the integrator: eq. 14 has a pole at s = 0 (omega_m^d integrates into the
worm-wheel angle), which violates the stabilisability/detectability assumptions of the Riccati
solution, so `mixsyn` refuses the plant as it stands. The pole is moved to s = -eps with
eps = 0.01 rad/s by default: four decades below the W_e low-frequency corner w_s e_s = 0.72 rad/s
and about six below the crossover, so the weights, not the shift, set the design (gamma changes by
less than 1e-6 between eps = 1e-4 and 1 rad/s). The controller then carries a zero at s = -eps; on the
true plant this leaves a slow, stable closed-loop mode near s = -eps (position drift of the worm
wheel at zero torque error), which does not show in the torque.

Fast modes: the synthesised K has one pole near -1e9 to -1e10 rad/s (from the high-frequency
roll-off of W_u); no loop sampled at 1 kHz or less can represent it, and a Tustin map would put it
at z ~ -1. Modes faster than `fast_mode_limit_rad_per_s` (1e5 rad/s, 16 kHz) are residualised
(singular perturbation, DC gain kept). The result is stored as continuous matrices in
hinf_design.json; the controller process discretises it (hinf_store.py, statespace.py).

Comparison with the published K (ICAR eq. 14), `python -m controller.control.hinf --check`: with the
model stiffness of spring 3 (105 N m/rad) the synthesised K is 2.5-2.8 dB above the published one
from 1 to 50 Hz; designing for k_s = 150 N m/rad (spring 1's finite-element value, CEP 2015 Table 2)
brings it within 0.4 dB (`--stiffness 150`), which suggests the published K was designed before the
springs were measured. Below 1 Hz the difference is the integrator shift: the published K has a
pole at -0.70 and a zero at -0.84 rad/s, and with the shift at the W_e corner w_s e_s = 0.72 rad/s
and k_s = 150 the synthesis matches it within 0.6 dB from 0.01 Hz up, where the default shift leaves
it 19 dB low at 0.01 Hz (controller.identify.reproduce_design; the controller keeps the default).
gamma comes out at 0.069-0.074 with CEP 2015's form of W_u and 0.455 with ICAR's (`WuConvention`),
not the paper's 0.137.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import control as ct
import numpy as np
import numpy.typing as npt
from scipy import linalg

from controller.control.hinf_store import DESIGN_FILE, StoredHinfController
from controller.control.published import (
    PUBLISHED_GAMMA,
    PUBLISHED_K,
    MixedSensitivityWeights,
    WuConvention,
    actuator_model,
    fixed_load_plant,
)
from controller.errors import ControlDesignError

DEFAULT_INTEGRATOR_SHIFT_RAD_PER_S = 0.01
DEFAULT_FAST_MODE_LIMIT_RAD_PER_S = 1.0e5


@dataclass(frozen=True, slots=True)
class HinfDesign:
    """Result of one synthesis."""

    controller: StoredHinfController
    gamma: float  # attenuation level reported by mixsyn (CEP 2015 reports 0.137)
    full_order: int
    residualised_poles_rad_per_s: tuple[complex, ...]


@dataclass(frozen=True, slots=True)
class KComparison:
    """K_synth(jw) / K_published(jw) over a frequency grid."""

    freqs_hz: tuple[float, ...]
    magnitude_difference_db: tuple[float, ...]  # 20 log10 |K_synth / K_pub|
    phase_difference_deg: tuple[float, ...]  # arg(K_synth / K_pub), wrapped to (-180, 180]

    @property
    def max_abs_magnitude_difference_db(self) -> float:
        return max(abs(v) for v in self.magnitude_difference_db)

    @property
    def max_abs_phase_difference_deg(self) -> float:
        return max(abs(v) for v in self.phase_difference_deg)


def shifted_plant(
    stiffness_nm_per_rad: float, integrator_shift_rad_per_s: float = DEFAULT_INTEGRATOR_SHIFT_RAD_PER_S
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Eq. 14 plant with its integrator s replaced by (s + eps)."""
    if not (math.isfinite(integrator_shift_rad_per_s) and integrator_shift_rad_per_s > 0.0):
        raise ControlDesignError(
            f"integrator_shift_rad_per_s={integrator_shift_rad_per_s}: must be finite and > 0"
        )
    num, den = fixed_load_plant(stiffness_nm_per_rad)
    return num, np.asarray(np.polymul(den[:-1], [1.0, integrator_shift_rad_per_s]), dtype=np.float64)


def _residualise_fast(
    a: npt.NDArray[np.float64],
    b: npt.NDArray[np.float64],
    c: npt.NDArray[np.float64],
    d: npt.NDArray[np.float64],
    limit: float,
) -> tuple[
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
    tuple[complex, ...],
]:
    """Singular perturbation of the modes with |s| > limit (real Schur form, slow modes first)."""
    eig = np.linalg.eigvals(a)
    fast = tuple(complex(p) for p in eig if abs(p) > limit)
    if not fast:
        return a, b, c, d, ()
    t, z, sdim = linalg.schur(a, output="real", sort=lambda re, im: math.hypot(re, im) <= limit)
    bt = z.T @ b
    ct_ = c @ z
    k = int(sdim)
    a11, a12, a22 = t[:k, :k], t[:k, k:], t[k:, k:]
    b1, b2 = bt[:k], bt[k:]
    c1, c2 = ct_[:, :k], ct_[:, k:]
    # t is block upper triangular, so A21 = 0 and x2 = -A22^-1 B2 u at the slow time scale.
    a22_inv_b2 = np.linalg.solve(a22, b2)
    return a11, b1 - a12 @ a22_inv_b2, c1, d - c2 @ a22_inv_b2, fast


def synthesise(
    stiffness_nm_per_rad: float,
    weights: MixedSensitivityWeights | None = None,
    *,
    integrator_shift_rad_per_s: float = DEFAULT_INTEGRATOR_SHIFT_RAD_PER_S,
    fast_mode_limit_rad_per_s: float = DEFAULT_FAST_MODE_LIMIT_RAD_PER_S,
    wu_convention: WuConvention = WuConvention.CEP,
) -> HinfDesign:
    """Mixed-sensitivity H-infinity controller for the eq. 14 plant (CEP 2015 sec. 4.3, Table 4)."""
    w = weights or MixedSensitivityWeights()
    num, den = shifted_plant(stiffness_nm_per_rad, integrator_shift_rad_per_s)
    g = ct.ss(ct.tf(num, den))
    we = ct.tf(*w.we())
    wu = ct.tf(*w.wu(wu_convention))
    with warnings.catch_warnings():
        # python-control 0.10 warns about its own use of the deprecated connect() inside augw.
        warnings.simplefilter("ignore", FutureWarning)
        try:
            k, _cl, info = ct.mixsyn(g, we, wu)
        except Exception as exc:  # slycot raises its own error classes
            raise ControlDesignError(f"H-infinity synthesis failed: {exc}") from exc
    gamma = float(info[0])
    a, b, c, d, fast = _residualise_fast(
        np.asarray(k.A, dtype=np.float64),
        np.asarray(k.B, dtype=np.float64),
        np.asarray(k.C, dtype=np.float64),
        np.asarray(k.D, dtype=np.float64),
        fast_mode_limit_rad_per_s,
    )
    stored = StoredHinfController(
        stiffness_nm_per_rad=float(stiffness_nm_per_rad),
        gamma=gamma,
        integrator_shift_rad_per_s=float(integrator_shift_rad_per_s),
        A=tuple(tuple(float(v) for v in row) for row in a),
        B=tuple(float(v) for v in b[:, 0]),
        C=tuple(float(v) for v in c[0, :]),
        D=float(d[0, 0]),
    )
    return HinfDesign(
        controller=stored, gamma=gamma, full_order=int(k.nstates), residualised_poles_rad_per_s=fast
    )


def controller_response(
    controller: StoredHinfController, freqs_hz: npt.ArrayLike
) -> npt.NDArray[np.complex128]:
    """K(jw) of a stored continuous controller."""
    a = np.array(controller.A, dtype=np.float64).reshape(controller.order, controller.order)
    b = np.array(controller.B, dtype=np.float64).reshape(-1, 1)
    c = np.array(controller.C, dtype=np.float64).reshape(1, -1)
    f = np.atleast_1d(np.asarray(freqs_hz, dtype=np.float64))
    eye = np.eye(controller.order)
    return np.array(
        [complex((c @ np.linalg.solve(1j * 2 * np.pi * fk * eye - a, b))[0, 0]) + controller.D for fk in f]
    )


def published_response(freqs_hz: npt.ArrayLike) -> npt.NDArray[np.complex128]:
    """K(jw) of ICAR eq. 14."""
    s = 1j * 2 * np.pi * np.atleast_1d(np.asarray(freqs_hz, dtype=np.float64))
    return np.asarray(np.polyval(PUBLISHED_K.num, s) / np.polyval(PUBLISHED_K.den, s), dtype=np.complex128)


def compare_with_published(controller: StoredHinfController, freqs_hz: npt.ArrayLike) -> KComparison:
    """Magnitude and phase of K_synth / K_published (ICAR eq. 14) at each frequency."""
    f = np.atleast_1d(np.asarray(freqs_hz, dtype=np.float64))
    ratio = controller_response(controller, f) / published_response(f)
    return KComparison(
        freqs_hz=tuple(float(v) for v in f),
        magnitude_difference_db=tuple(float(v) for v in 20.0 * np.log10(np.abs(ratio))),
        phase_difference_deg=tuple(float(v) for v in np.degrees(np.angle(ratio))),
    )


def mixed_sensitivity_peak(
    controller_freq_response: npt.NDArray[np.complex128],
    stiffness_nm_per_rad: float,
    freqs_hz: npt.ArrayLike,
    weights: MixedSensitivityWeights | None = None,
) -> float:
    """max_w sqrt(|W_e S|^2 + |W_u K S|^2) on the true (unshifted) eq. 14 plant, over the grid."""
    w = weights or MixedSensitivityWeights()
    f = np.atleast_1d(np.asarray(freqs_hz, dtype=np.float64))
    s = 1j * 2 * np.pi * f
    num, den = fixed_load_plant(stiffness_nm_per_rad)
    g = np.polyval(num, s) / np.polyval(den, s)
    k = controller_freq_response
    sens = 1.0 / (1.0 + g * k)
    we = np.polyval(w.we()[0], s) / np.polyval(w.we()[1], s)
    wu = np.polyval(w.wu()[0], s) / np.polyval(w.wu()[1], s)
    return float(np.max(np.sqrt(np.abs(we * sens) ** 2 + np.abs(wu * k * sens) ** 2)))


def design_all_springs(
    integrator_shift_rad_per_s: float = DEFAULT_INTEGRATOR_SHIFT_RAD_PER_S,
) -> dict[int, HinfDesign]:
    """One design per spring of CEP 2015 Table 2 (model stiffness 84, 94, 105 N m/rad)."""
    return {
        n: synthesise(
            actuator_model(n).stiffness_nm_per_rad, integrator_shift_rad_per_s=integrator_shift_rad_per_s
        )
        for n in (1, 2, 3)
    }


def design_file_content(designs: dict[int, HinfDesign]) -> dict[str, object]:
    w = MixedSensitivityWeights()
    return {
        "description": (
            "Mixed-sensitivity H-infinity torque controllers, CEP 2015 sec. 4.3, Table 4 weights; "
            "continuous K(s): torque error [N m] -> motor velocity [rad/s]. Generated by "
            "controller.control.hinf.regenerate_design_file()."
        ),
        "weights": {
            "ms_db": w.ms_db,
            "ws_rad_per_s": w.ws_rad_per_s,
            "es": w.es,
            "mu_db": w.mu_db,
            "wu_rad_per_s": w.wu_rad_per_s,
            "eu": w.eu,
        },
        "designs": {str(n): d.controller.to_dict() for n, d in sorted(designs.items())},
    }


def regenerate_design_file(path: Path = DESIGN_FILE) -> dict[int, HinfDesign]:
    """Synthesise for springs 1-3 and write the JSON the controller process loads."""
    designs = design_all_springs()
    path.write_text(json.dumps(design_file_content(designs), indent=1) + "\n")
    return designs


def main(argv: list[str] | None = None) -> int:
    """Regenerate hinf_design.json and print gamma and the comparison with the published K."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m controller.control.hinf", description=main.__doc__)
    parser.add_argument("--check", action="store_true", help="compare with the stored file, do not write")
    parser.add_argument(
        "--stiffness",
        type=float,
        default=None,
        help="design for this k_s [N m/rad] only, print, do not write",
    )
    args = parser.parse_args(argv)
    if args.stiffness is not None:
        designs = {0: synthesise(args.stiffness)}
    else:
        designs = design_all_springs() if args.check else regenerate_design_file()
    freqs = [1.0, 5.0, 10.0, 20.0, 50.0]
    print(f"published gamma (CEP 2015): {PUBLISHED_GAMMA}")
    for n, d in sorted(designs.items()):
        cmp = compare_with_published(d.controller, freqs)
        mags = " ".join(f"{m:+.2f}" for m in cmp.magnitude_difference_db)
        phases = " ".join(f"{p:+.1f}" for p in cmp.phase_difference_deg)
        label = f"spring {n}" if n else "design"
        print(
            f"{label} (k_s {d.controller.stiffness_nm_per_rad:g}): gamma {d.gamma:.4f}, order "
            f"{d.full_order} -> {d.controller.order}; |K/K_pub| dB at {freqs} Hz: {mags}; phase deg: {phases}"
        )
    if args.check and args.stiffness is None:
        from controller.control.hinf_store import load_designs

        stored = load_designs()
        worst = max(
            float(
                np.max(
                    np.abs(
                        controller_response(stored[n], freqs) / controller_response(d.controller, freqs) - 1
                    )
                )
            )
            for n, d in designs.items()
        )
        print(f"largest relative difference from the stored file: {worst:.2e}")
        return 0 if worst < 1e-6 else 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
