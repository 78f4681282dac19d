"""The device under test on the simulated orthosis, through the lockstep path (no bus, no sleeping).

Each `step()` is one SYNC cycle of controller.sim.lockstep: the command computed from the feedback
latched at this SYNC takes effect at the next one, as on the CAN bus. The reference torque is the
simulator's ground truth (the spring torque on the knee), standing in for the external torque
sensor of CEP 2015 sec. 3.1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.control.published import PUBLISHED_LOOP_RATE_HZ
from controller.control.sensing import SensedState, SpringCalibration, TorqueSensing
from controller.control.torque import TorqueController, make_torque_controller
from controller.device.drive_io import DriveCommand
from controller.errors import ConfigurationError
from controller.identify.dut import (
    DesiredTorque,
    DutCommand,
    DutSample,
    FreeKnee,
    HeldKnee,
    Idle,
    Impedance,
    ImposedKneeMotion,
    KneeFixture,
    MotionProfile,
    MotorVelocity,
)
from controller.modes import PatientBehaviour, TorqueControllerKind
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import PlantParameters, default_parameters
from controller.plant.patient import CompliantPatient, HeldPatient
from controller.sim.lockstep import (
    CW_ENABLE_OPERATION,
    CW_SHUTDOWN,
    MAX_TARGET_RPM,
    LockstepDriveIO,
    SimulatedClock,
)


class ImposedMotionPatient:
    """A stiff PD that drags the knee along a profile: the second motor of Kong 2009 sec. V-B, or a
    person imposing oscillations on the output shaft (CEP 2015 sec. 4.4)."""

    behaviour = PatientBehaviour.RESISTING  # a resisting patient whose intent is the test profile

    def __init__(
        self,
        profile: MotionProfile,
        start_s: float,
        *,
        stiffness_nm_per_rad: float = 3000.0,
        damping_nm_s_per_rad: float = 50.0,
    ) -> None:
        self.profile = profile
        self.start_s = start_s
        self.stiffness_nm_per_rad = stiffness_nm_per_rad
        self.damping_nm_s_per_rad = damping_nm_s_per_rad

    @property
    def constrains_leg(self) -> bool:
        return False

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        angle, velocity = self.profile(t_s - self.start_s)
        return self.stiffness_nm_per_rad * (angle - knee_angle_rad) + self.damping_nm_s_per_rad * (
            velocity - knee_velocity_rad_per_s
        )

    def gait_progress(self, t_s: float) -> float | None:
        return None


@dataclass(frozen=True, slots=True)
class LockstepOptions:
    spring_number: int = 3
    loop_rate_hz: float = PUBLISHED_LOOP_RATE_HZ
    torque_controller: TorqueControllerKind = TorqueControllerKind.HINF
    measurement_noise_nm: float = 0.0  # white noise added to the torque estimate (noisy-sensor tests)
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.loop_rate_hz) and 100.0 <= self.loop_rate_hz <= 1000.0):
            raise ConfigurationError(f"loop_rate_hz={self.loop_rate_hz}: must lie in [100, 1000] Hz")
        if not (math.isfinite(self.measurement_noise_nm) and self.measurement_noise_nm >= 0.0):
            raise ConfigurationError(
                f"measurement_noise_nm={self.measurement_noise_nm}: must be finite, >= 0"
            )


class LockstepDut:
    """DeviceUnderTest on a SimulatedOrthosis; ground truth exposed for tests through `orthosis`."""

    def __init__(
        self,
        options: LockstepOptions | None = None,
        *,
        params: PlantParameters | None = None,
        torque_controller: TorqueController | None = None,
        calibration: SpringCalibration | None = None,
    ) -> None:
        self.options = options or LockstepOptions()
        o = self.options
        plant = params if params is not None else default_parameters(o.spring_number)
        self.orthosis = SimulatedOrthosis(plant, HeldPatient(), knee_angle_rad=0.0)
        self.clock = SimulatedClock()
        self.io = LockstepDriveIO(self.orthosis, self.clock)
        self._dt = 1.0 / o.loop_rate_hz
        self.sensing = TorqueSensing(
            calibration or SpringCalibration.published(o.spring_number), o.loop_rate_hz
        )
        self.torque_controller: TorqueController = torque_controller or make_torque_controller(
            o.torque_controller,
            self._dt,
            spring_number=o.spring_number,
            stiffness_nm_per_rad=plant.spring.stiffness_compression_nm_per_rad,
        )
        self._last_rpm = 0.0
        self._rng = np.random.default_rng(o.seed)
        self._command: DutCommand = Idle()
        self._last_kind: type | None = None
        self.io.sync()
        first = self._sense()
        self._sample = self._make_sample(first, first.torque_nm, 0.0, 0.0)

    # -- DeviceUnderTest --------------------------------------------------------------------------

    @property
    def loop_rate_hz(self) -> float:
        return self.options.loop_rate_hz

    @property
    def has_reference_torque(self) -> bool:
        return True

    def set_fixture(self, fixture: KneeFixture) -> None:
        o = self.orthosis
        if isinstance(fixture, HeldKnee):
            o.set_patient(HeldPatient())
        elif isinstance(fixture, FreeKnee):
            # The shank hangs at the present knee angle: gravity does not preload the spring.
            o.set_thigh_angle(o.true_knee_angle_rad)
            o.set_patient(CompliantPatient())
        elif isinstance(fixture, ImposedKneeMotion):
            o.set_patient(ImposedMotionPatient(fixture.profile, start_s=o.time_s))
        else:  # pragma: no cover - the union is closed
            raise ConfigurationError(f"fixture {fixture!r}: unknown")

    def apply(self, command: DutCommand) -> None:
        if type(command) is not self._last_kind and isinstance(command, DesiredTorque | Impedance):
            # Entering the torque loop from another mode: continue from the set-point now applied.
            self.torque_controller.reset_bumpless(self._last_rpm, 0.0, self._sample.measured_torque_nm)
        self._last_kind = type(command)
        self._command = command

    def step(self) -> None:
        self.io.sync()
        sensed = self._sense()
        measured = self._measured_torque(sensed)
        desired, rpm = self._control(sensed, measured)
        cw = CW_SHUTDOWN if isinstance(self._command, Idle) else CW_ENABLE_OPERATION
        rpm_int = max(-MAX_TARGET_RPM, min(MAX_TARGET_RPM, round(rpm)))
        self.io.write_command(DriveCommand(controlword=cw, target_velocity_rpm=rpm_int))
        self._sample = self._make_sample(sensed, measured, desired, float(rpm_int))
        self._last_rpm = float(rpm_int)
        self.orthosis.step(self._dt)
        self.clock.advance(self._dt)

    def read(self) -> DutSample:
        return self._sample

    # -- internals --------------------------------------------------------------------------------

    def _sense(self) -> SensedState:
        return self.sensing.update(self.io.read_feedback())

    def _measured_torque(self, sensed: SensedState) -> float:
        noise = self.options.measurement_noise_nm
        return sensed.torque_nm + (float(self._rng.normal(0.0, noise)) if noise > 0.0 else 0.0)

    def _control(self, sensed: SensedState, measured: float) -> tuple[float, float]:
        cmd = self._command
        if isinstance(cmd, MotorVelocity):
            return 0.0, cmd.velocity_rpm
        if isinstance(cmd, Idle):
            return 0.0, 0.0
        if isinstance(cmd, DesiredTorque):
            desired = cmd.torque_nm
        else:
            # CEP 2015 eq. 15 with a still reference: tau_d = k_v (theta_d - theta_l) - b_v dtheta_l.
            desired = (
                cmd.stiffness_nm_per_rad * (cmd.reference_angle_rad - sensed.knee_angle_rad)
                - cmd.damping_nm_s_per_rad * sensed.knee_velocity_rad_per_s
            )
        return desired, self.torque_controller.update(desired, measured, self._dt)

    def _make_sample(self, sensed: SensedState, measured: float, desired: float, rpm: float) -> DutSample:
        feedback = self.io.read_feedback()
        return DutSample(
            t_s=sensed.timestamp_s,
            motor_position_counts=feedback.motor_position_counts,
            output_position_counts=feedback.output_position_counts,
            motor_velocity_rpm=sensed.motor_velocity_rpm,
            knee_angle_rad=sensed.knee_angle_rad,
            knee_velocity_rad_per_s=sensed.knee_velocity_rad_per_s,
            desired_torque_nm=desired,
            measured_torque_nm=measured,
            motor_velocity_command_rpm=rpm,
            reference_torque_nm=self.orthosis.true_spring_torque_nm,
        )
