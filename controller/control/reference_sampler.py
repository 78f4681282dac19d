"""The gait reference's angle and velocity at one progress, both from one set of harmonics.

`GaitReference.angle_rad` and `.velocity_rad_per_s` each evaluate the 6-harmonic Fourier series
(12 trigonometric calls apiece, in a Python loop); the impedance modes need both every tick. The
sampler evaluates cos(k w) and sin(k w) once and forms both sums from them, in a function generated
for the fitted coefficients: the same operations in the same order as gait_reference's
`_raw_angle` and `_raw_slope`, so the values are bit-for-bit those of the two methods
(tests/controller/control/test_reference_sampler.py compares them).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from controller.control import gait_reference
from controller.control.gait_reference import NATIVE_MIN_RAD, NATIVE_RANGE_RAD, GaitReference


def _compile_raw() -> Callable[[float], tuple[float, float]]:
    """(raw angle, raw slope per cycle) at progress p in [0, 1), unrolled over the harmonics."""
    a0 = gait_reference._A0
    a = gait_reference._A
    b = gait_reference._B
    n = gait_reference.HARMONICS
    lines = ["def raw(p):", "    w = 6.283185307179586 * p"]  # 2.0 * math.pi, as in _raw_angle
    assert 2.0 * math.pi == 6.283185307179586
    for k in range(1, n + 1):
        lines.append(f"    c{k} = _cos({k} * w)")
        lines.append(f"    s{k} = _sin({k} * w)")
    lines.append(f"    y = {a0!r}")
    for k in range(1, n + 1):
        lines.append(f"    y += ({a[k - 1]!r}) * c{k} + ({b[k - 1]!r}) * s{k}")
    lines.append("    v = 0.0")
    for k in range(1, n + 1):
        m = 2.0 * math.pi * k  # as _raw_slope's m, evaluated in the same order
        lines.append(f"    v += ({m!r}) * (({-a[k - 1]!r}) * s{k} + ({b[k - 1]!r}) * c{k})")
    lines.append("    return y, v")
    namespace: dict[str, object] = {"_cos": math.cos, "_sin": math.sin}
    exec("\n".join(lines) + "\n", namespace)  # generated from the fitted float coefficients
    raw = namespace["raw"]
    assert callable(raw)
    return raw


_raw = _compile_raw()


class ReferenceSampler:
    """`sample(p)` = (reference.angle_rad(p), reference.velocity_rad_per_s(p)), in one evaluation."""

    __slots__ = ("_cycle_time_s", "_minimum_angle_rad", "_scale", "reference")

    def __init__(self, reference: GaitReference) -> None:
        self.reference = reference
        self._minimum_angle_rad = reference.minimum_angle_rad
        self._scale = reference.range_of_motion_rad / NATIVE_RANGE_RAD  # GaitReference._scale
        self._cycle_time_s = reference.cycle_time_s

    def sample(self, progress: float) -> tuple[float, float]:
        """Knee angle [rad] and velocity [rad/s] of the reference at gait progress (wraps)."""
        raw_angle, raw_slope = _raw(progress % 1.0)
        scale = self._scale
        return (
            self._minimum_angle_rad + (raw_angle - NATIVE_MIN_RAD) * scale,
            raw_slope * scale / self._cycle_time_s,
        )
