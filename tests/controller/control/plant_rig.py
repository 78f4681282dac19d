"""Closed-loop tests of the control chain on the simulated orthosis (controller/plant), through the
one lockstep path (controller.sim.chain_rig): SYNC, chain tick, one sample of transport delay."""

from __future__ import annotations

from collections.abc import Callable

from controller.control.chain import ControlChain, TickOutput
from controller.control.sensing import SpringCalibration, TorqueSensing
from controller.control.torque import TorqueController
from controller.identify.dut import MotionProfile
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.plant.patient import HeldPatient, ImposedMotionPatient
from controller.sim.chain_rig import LockstepRig

SPRING = 3


def sensing(rate_hz: float) -> TorqueSensing:
    return TorqueSensing(SpringCalibration.published(SPRING), rate_hz)


def make_rig(chain: ControlChain, *, knee_angle_rad: float = 0.0) -> LockstepRig:
    """The chain on the orthosis with spring 3, the knee held at `knee_angle_rad`."""
    orthosis = SimulatedOrthosis(default_parameters(SPRING), HeldPatient(), knee_angle_rad=knee_angle_rad)
    return LockstepRig(orthosis, chain)


def chain_rig(controller: TorqueController, **chain_options: object) -> tuple[ControlChain, LockstepRig]:
    chain = ControlChain(sensing(1.0 / controller.dt_s), controller, **chain_options)  # type: ignore[arg-type]
    return chain, make_rig(chain)


def move_knee(rig: LockstepRig, knee: Callable[[float], float]) -> None:
    """Impose the knee angle knee(t) (t from now) with a stiff external drive."""
    h = 1e-4

    def profile(t_s: float) -> tuple[float, float]:
        return knee(t_s), (knee(t_s + h) - knee(t_s - h)) / (2.0 * h)

    moved: MotionProfile = profile
    rig.orthosis.set_patient(ImposedMotionPatient(moved, start_s=rig.orthosis.time_s))


def run(rig: LockstepRig, seconds: float) -> list[TickOutput]:
    """Step; the chain drives the motor whenever it is enabled."""
    outs = []
    for _ in range(round(seconds / rig.dt_s)):
        if rig.chain.enabled:
            rig.drive_with_chain()
        outs.append(rig.step())
    return outs
