"""The device under test on the simulated orthosis, through the one lockstep path (no bus, no sleeping).

Every command runs through the controller's own `ControlChain` on a `controller.sim.chain_rig.LockstepRig`:
a desired torque is the chain's torque-tracking mode (a constant `StepTorque`), a tracked signal is
that mode with the generator itself, an impedance is the fixed-impedance mode about an angle
(CEP 2015 eq. 17), and a motor velocity is the rig's direct velocity path (torque loop bypassed).
Each `step()` is one SYNC cycle: the command computed from the feedback latched at this SYNC takes
effect at the next one, as on the CAN bus. The reference torque is the simulator's ground truth (the
spring torque on the knee), standing in for the external torque sensor of CEP 2015 sec. 3.1.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from controller.control.chain import ControlChain
from controller.control.drive_units import DriveMeasurement
from controller.control.published import PUBLISHED_LOOP_RATE_HZ
from controller.control.sensing import SensedState, SpringCalibration, TorqueSensing
from controller.control.torque import TorqueController, make_torque_controller
from controller.device.drive_io import RigDrive
from controller.errors import ConfigurationError
from controller.identify.chain_route import route_command, sample_of
from controller.identify.dut import (
    DutCommand,
    DutSample,
    FreeKnee,
    HeldKnee,
    Idle,
    ImposedKneeMotion,
    KneeFixture,
)
from controller.modes import TorqueControllerKind
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import PlantParameters, default_parameters
from controller.plant.patient import CompliantPatient, HeldPatient, imposed_motion_patient
from controller.sim.chain_rig import LockstepRig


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


class NoisyTorqueSensing(TorqueSensing):
    """The chain's sensing with white noise on the torque estimate (noisy-sensor tests)."""

    def __init__(
        self, calibration: SpringCalibration, sample_rate_hz: float, noise_nm: float, seed: int
    ) -> None:
        super().__init__(calibration, sample_rate_hz)
        self._noise_nm = noise_nm
        self._rng = np.random.default_rng(seed)

    def update(self, feedback: DriveMeasurement) -> SensedState:
        sensed = super().update(feedback)
        noise = float(self._rng.normal(0.0, self._noise_nm))
        return dataclasses.replace(sensed, torque_nm=sensed.torque_nm + noise)


class LockstepDut:
    """DeviceUnderTest on a SimulatedOrthosis; ground truth exposed for tests through `orthosis`."""

    def __init__(
        self,
        options: LockstepOptions | None = None,
        *,
        params: PlantParameters | None = None,
        torque_controller: TorqueController | None = None,
        calibration: SpringCalibration | None = None,
        orthosis: SimulatedOrthosis | None = None,
    ) -> None:
        self.options = options or LockstepOptions()
        o = self.options
        plant = params if params is not None else default_parameters(o.spring_number)
        self.orthosis = orthosis or SimulatedOrthosis(plant, HeldPatient(), knee_angle_rad=0.0)
        dt = 1.0 / o.loop_rate_hz
        cal = calibration or SpringCalibration.published(o.spring_number)
        sensing = (
            NoisyTorqueSensing(cal, o.loop_rate_hz, o.measurement_noise_nm, o.seed)
            if o.measurement_noise_nm > 0.0
            else TorqueSensing(cal, o.loop_rate_hz)
        )
        controller = torque_controller or make_torque_controller(
            o.torque_controller,
            dt,
            spring_number=o.spring_number,
            stiffness_nm_per_rad=plant.spring.stiffness_compression_nm_per_rad,
        )
        # Mode changes complete within one tick, and a spring engages about its angle at once (no
        # engagement blend): a test's desired torque and impedance reference are its excitation,
        # which the console's blends would low-pass.
        self.chain = ControlChain(
            sensing, controller, mode_transition_s=dt / 2.0, engagement_speed_rad_per_s=None
        )
        self.rig = LockstepRig(self.orthosis, self.chain)
        self.clock = self.rig.clock
        self.io = self.rig.io
        self._command: DutCommand = Idle()
        self.io.sync()
        first = self.chain.sensing.update(self.chain.sensing.units.measurement(self.io.read_feedback()))
        self._sample = DutSample(
            t_s=first.timestamp_s,
            motor_position_counts=self.io.read_feedback().motor_position_counts,
            output_position_counts=self.io.read_feedback().output_position_counts,
            motor_velocity_rad_per_s=first.motor_velocity_rad_per_s,
            knee_angle_rad=first.knee_angle_rad,
            knee_velocity_rad_per_s=first.knee_velocity_rad_per_s,
            desired_torque_nm=0.0,
            measured_torque_nm=first.torque_nm,
            motor_velocity_command_rad_per_s=0.0,
            reference_torque_nm=self.orthosis.true_spring_torque_nm,
        )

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
            o.set_patient(imposed_motion_patient(fixture.motion))
        else:  # pragma: no cover - the union is closed
            raise ConfigurationError(f"fixture {fixture!r}: unknown")

    def apply(self, command: DutCommand) -> None:
        drive, velocity = route_command(self.chain, command, self._command)
        self._command = command
        if drive is RigDrive.OFF:
            self.rig.power_off()
        elif drive is RigDrive.VELOCITY:
            self.rig.drive_velocity(velocity)
        else:
            self.rig.drive_with_chain()

    def step(self) -> None:
        rig = self.rig
        # The reference is read at the SYNC, as a torque sensor node sends it with the drive's
        # TPDOs: before the step, which latches the feedback and then advances the physics.
        reference_nm = self.orthosis.true_spring_torque_nm
        out = rig.step()
        self._sample = sample_of(out, self.io.read_feedback(), rig.sent_rad_per_s, reference_nm)

    def read(self) -> DutSample:
        return self._sample
