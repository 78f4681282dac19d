"""Assessments on the simulated orthosis (lockstep twin): each figure measured beside the simulated
patient's known value, and its error. The spastic patient (threshold, reflex gain, tone) runs the
velocity-resistance assessment, the resisting patient (stiffness, flexion limit) the passive
stiffness. The seconds are ignored: each assessment runs its protocol to the end.

    python -m bench.bench_assess        (or: genu bench assess)
"""

from __future__ import annotations

import time
from typing import Any

from controller.assess.twin import RESISTING, SPASTIC, assess_twin, resisting_figures, spastic_figures
from controller.contract.enums import AssessmentKind

Figure = dict[str, Any]


def run(seconds: float, **_: Any) -> list[Figure]:
    out: list[Figure] = []
    for label, patient, kind, figures_of in (
        ("spastic", SPASTIC, AssessmentKind.VELOCITY_RESISTANCE, spastic_figures),
        ("resisting", RESISTING, AssessmentKind.PASSIVE_STIFFNESS, resisting_figures),
    ):
        start = time.monotonic()
        result = assess_twin(patient, kind)
        wall = time.monotonic() - start
        for f in figures_of(result):
            error = f.error
            out.append(
                {
                    "bench": "assess",
                    "figure": f"{label} patient: {f.name}",
                    "value": f.measured,
                    "unit": f.unit,
                    "condition": f"{kind.value} on the lockstep twin ({wall:.0f} s wall); error "
                    + (
                        "none measured"
                        if error is None
                        else f"{error:+.3g} {f.unit} ({error / f.known:+.1%})"
                    ),
                    "anchor": "the simulated patient's known value",
                    "anchor_value": f.known,
                }
            )
    return out


if __name__ == "__main__":
    for fig in run(0.0):
        known = f"(known {fig['anchor_value']:.4g})"
        print(f"{fig['figure']}: {fig['value']:.4g} {fig['unit']} {known}; {fig['condition']}")
