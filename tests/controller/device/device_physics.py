"""A small DrivePhysics for the device-layer tests: a motor under a first-order velocity loop, a rigid gear.

It implements controller.plant.interface.DrivePhysics and nothing of the SEA or the leg: the device
tests check the drive and the bus, not the plant.
"""

from __future__ import annotations

from controller.modes import PatientBehaviour
from controller.plant.patient import Patient

MOTOR_COUNTS_PER_REV = 4096
OUTPUT_COUNTS_PER_REV = 2000
GEAR_RATIO = 150


class FirstOrderMotor:
    def __init__(
        self,
        time_constant_s: float = 0.005,
        amps_per_rpm_per_s: float = 1e-5,
        amps_per_rpm: float = 5e-4,
        coast_time_constant_s: float = 0.05,
    ) -> None:
        self.time_constant_s = time_constant_s
        self.amps_per_rpm_per_s = amps_per_rpm_per_s
        self.amps_per_rpm = amps_per_rpm
        self.coast_time_constant_s = coast_time_constant_s
        self.powered = False
        self.target_rpm = 0.0
        self.velocity_rpm = 0.0
        self.position_rev = 0.0
        self.current = 0.0
        self.current_limit_a: float | None = None
        self.spring_broken = False
        self.behaviour = PatientBehaviour.HELD

    def set_power_stage(self, enabled: bool) -> None:
        self.powered = enabled

    def set_target_velocity_rpm(self, rpm: float) -> None:
        self.target_rpm = rpm

    def set_current_limit_a(self, limit_a: float, peak_a: float | None = None) -> None:
        self.current_limit_a = limit_a if peak_a is None else peak_a

    def inject_spring_break(self) -> None:
        self.spring_broken = True

    def clear_faults(self) -> None:
        self.spring_broken = False

    def set_patient(self, patient: Patient) -> None:
        self.behaviour = patient.behaviour

    def step(self, dt_s: float) -> None:
        before = self.velocity_rpm
        if self.powered:
            self.velocity_rpm += (self.target_rpm - self.velocity_rpm) * min(1.0, dt_s / self.time_constant_s)
            accel = (self.velocity_rpm - before) / dt_s if dt_s > 0 else 0.0
            self.current = self.amps_per_rpm_per_s * accel + self.amps_per_rpm * self.velocity_rpm
        else:
            self.velocity_rpm -= self.velocity_rpm * min(1.0, dt_s / self.coast_time_constant_s)
            self.current = 0.0
        self.position_rev += 0.5 * (before + self.velocity_rpm) / 60.0 * dt_s

    @property
    def motor_position_counts(self) -> int:
        return round(self.position_rev * MOTOR_COUNTS_PER_REV)

    @property
    def motor_velocity_rpm(self) -> float:
        return self.velocity_rpm

    @property
    def output_position_counts(self) -> int:
        return round(self.position_rev / GEAR_RATIO * OUTPUT_COUNTS_PER_REV)

    @property
    def current_a(self) -> float:
        return self.current


def make(settings: object) -> FirstOrderMotor:
    """Factory for `genu sim --physics device_physics:make`."""
    return FirstOrderMotor()
