"""What the drive's velocity measurement does to the torque loop (docs/epos24.md, "0x606C is quantised").

Without 0x2008 bit 3 the EPOS measures the motor velocity as the count difference per millisecond:
its velocity PI sees the velocity averaged over 1 ms (a half-millisecond delay, which the design
check models with `LoopPlant.velocity_average_s`) and quantised to 1 qc/ms
(14.65 rpm, 1.53 rad/s at 4096 qc/rev).
The quantisation acts as measurement noise on that loop: uniform, variance q^2/12, held for each
millisecond. Its spring torque is tau_n = -G(s) M(s) n, the plant the set-point sees (eq. 14 with
the exact velocity: with Table 3's velocity PI, eq. 14 fed the 1 ms average is itself unstable, see
docs/epos24.md) times the averaging M; `torque_ripple_rms_nm` integrates |G M|^2 against the held
noise's spectrum. It is the torque with the outer torque loop open: above the torque loop's
crossover (a few Hz), where this noise lies, that loop barely changes it.
"""

from __future__ import annotations

import math

import numpy as np

from controller.control.design_check import LoopPlant
from controller.control.published import ActuatorModel


def torque_ripple_rms_nm(model: ActuatorModel, step_rad_per_s: float, sample_s: float = 0.001) -> float:
    """RMS spring torque caused by a velocity measurement quantised to `step_rad_per_s` every `sample_s`."""
    valid_step = math.isfinite(step_rad_per_s) and step_rad_per_s >= 0.0
    if not (valid_step and math.isfinite(sample_s) and 0.0 < sample_s <= 0.01):
        raise ValueError(
            f"step_rad_per_s={step_rad_per_s}, sample_s={sample_s}: must be finite, >= 0 and in (0, 0.01] s"
        )
    if step_rad_per_s == 0.0:
        return 0.0
    plant = LoopPlant(model)
    num, den = plant.transfer_function()  # per rad/s of set-point
    f = np.linspace(0.05, 0.5 / sample_s, 20000)
    s = 1j * 2.0 * np.pi * f
    tau = sample_s / 4.0
    averaging = (1.0 - s * tau) / (1.0 + s * tau)
    gain = np.abs(np.polyval(num, s) / np.polyval(den, s) * averaging)  # N m per rad/s of noise
    variance = step_rad_per_s**2 / 12.0
    psd = 2.0 * variance * sample_s * np.sinc(f * sample_s) ** 2  # one-sided, (rad/s)^2/Hz
    return float(math.sqrt(np.trapezoid(gain**2 * psd, f)))
