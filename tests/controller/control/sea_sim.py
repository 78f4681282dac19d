"""A linear SEA for closed-loop tests of the control chain: CEP 2015 eq. 5-9 with the EPOS
velocity PI, the knee held or moved by the test, encoders quantised as the drive counts them.

Exactly discretised (zero-order hold on the set-point and the knee angle) at the loop period.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from controller.control.published import ActuatorModel
from controller.device.drive_io import DriveFeedback


class SeaSimulation:
    def __init__(self, model: ActuatorModel, dt_s: float, delay_samples: int = 1) -> None:
        m = model
        n, kt, kp, ki, j, b, ks = (
            m.gear_ratio,
            m.torque_constant,
            m.velocity_kp,
            m.velocity_ki,
            m.inertia_kg_m2,
            m.damping_nm_s_per_rad,
            m.stiffness_nm_per_rad,
        )
        # x = [theta_ww, omega_ww, integral of the motor velocity error]; u = [omega_m^d rad/s, theta_l]
        a = np.array(
            [
                [0.0, 1.0, 0.0],
                [-ks / j, -(b + n * kt * kp * n) / j, n * kt * ki / j],
                [0.0, -n, 0.0],
            ]
        )
        bm = np.array(
            [
                [0.0, 0.0],
                [n * kt * kp / j, ks / j],
                [1.0, 0.0],
            ]
        )
        c = np.eye(3)
        d = np.zeros((3, 2))
        self._a, self._b, _, _, _ = signal.cont2discrete((a, bm, c, d), dt_s, method="zoh")
        self.model = model
        self.dt_s = dt_s
        self.x = np.zeros(3)
        self.knee_angle_rad = 0.0
        self.t_s = 0.0
        self._queue = [0.0] * delay_samples

    def feedback(self) -> DriveFeedback:
        theta_ww = float(self.x[0])
        n = self.model.gear_ratio
        return DriveFeedback(
            statusword=0x0637,
            motor_position_counts=math.floor(theta_ww * n * 4096 / (2 * math.pi) + 0.5),
            motor_velocity_rpm=round(float(self.x[1]) * n * 60 / (2 * math.pi)),
            output_position_counts=math.floor(self.knee_angle_rad * 2000 / (2 * math.pi) + 0.5),
            current_ma=0,
            timestamp_s=self.t_s,
        )

    @property
    def torque_nm(self) -> float:
        return self.model.stiffness_nm_per_rad * (float(self.x[0]) - self.knee_angle_rad)

    def step(self, command_rpm: float, knee_angle_rad: float | None = None) -> None:
        self._queue.append(command_rpm)
        applied = self._queue.pop(0)
        knee = self.knee_angle_rad if knee_angle_rad is None else knee_angle_rad
        u = np.array([applied * 2 * math.pi / 60, knee])
        self.x = self._a @ self.x + self._b @ u
        self.knee_angle_rad = knee
        self.t_s += self.dt_s
