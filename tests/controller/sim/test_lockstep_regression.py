"""The lockstep path's numbers are pinned: speeding it up must not change what it computes.

`lockstep_reference.npz` (next to this file) holds every tick's output of four short runs through
the one lockstep path (LockstepRig: LockstepDriveIO SYNC -> ControlChain.tick -> SimulatedOrthosis):

* chirp: the benchmark's run (LockstepDut, published H-infinity K(z), leg held, a fast chirp);
* free: a moving leg (a spring-damper patient defined here) under a DOB controller tracking a sine,
  starting near the flexion hard stop, so the patient, gravity, damping and hard-stop paths run;
* modes: a PI controller through fixed and variable impedance, a direct velocity set-point, power
  off and back, with a set-point delay in the drive (the delayed set-point queue);
* engage: an H-infinity controller engaging variable impedance with the knee 1.1 rad from the gait
  reference, then a fixed-impedance spring mid-blend (the engagement blend, controller/control/
  engagement.py; the free and modes runs' chains have none, as when they were recorded).

The plant parameters are stored in the file too (as JSON), so a recalibration of the defaults does
not move the reference. How it was produced: `python -m tests.controller.sim.test_lockstep_regression`
(run from the repository root) on the code before the lockstep speed-up of the rig, chain and
physics hot paths (git 90f6669); it writes the file from `record()` below. One channel was then
re-recorded on purpose, with the stored plant: `chirp/dut_reference_torque_nm`, when LockstepDut
began to read its reference torque at the SYNC instead of after the physics step (the new channel
is the old one delayed by exactly one tick; every other channel was unchanged). The engage run was
added later with the stored plant, the three earlier runs' stored channels kept as they were. The test re-runs
`record()` on the present code and compares every channel: identical up to float rounding (rtol
1e-9; the runs are closed-loop and quantised, so any change of the arithmetic beyond rounding shows
up as a count flipping and a far larger difference).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.control.chain import ControlChain, TickOutput
from controller.control.engagement import ENGAGEMENT_SPEED_RAD_PER_S
from controller.control.impedance import ImpedanceParameters
from controller.control.sensing import SpringCalibration, TorqueSensing
from controller.control.torque import make_torque_controller
from controller.control.torque_signals import ChirpTorque, SineTorque
from controller.identify.dut import TrackedSignal
from controller.identify.lockstep_dut import LockstepDut, LockstepOptions
from controller.modes import ControlMode, GaitPhase, TorqueControllerKind
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import (
    DriveParameters,
    LegParameters,
    PlantParameters,
    SpringParameters,
    default_parameters,
)
from controller.plant.patient import HeldPatient
from controller.sim.chain_rig import LockstepRig

REFERENCE = Path(__file__).with_name("lockstep_reference.npz")
RATE_HZ = 200.0
Channels = dict[str, list[float]]


class _SpringDamperPatient:
    """A relaxed leg with some tone: a fixed law here, so the reference does not follow patient.py."""

    @property
    def constrains_leg(self) -> bool:
        return False

    def torque_nm(self, t_s: float, knee_angle_rad: float, knee_velocity_rad_per_s: float) -> float:
        return -3.0 * (knee_angle_rad - 0.6) - 0.4 * knee_velocity_rad_per_s + 0.5 * math.sin(3.0 * t_s)

    def gait_progress(self, t_s: float) -> float | None:
        return None


def _plant_from_json(text: str) -> PlantParameters:
    d = json.loads(text)
    return PlantParameters(
        spring=SpringParameters(**d["spring"]),
        drive=DriveParameters(**d["drive"]),
        leg=LegParameters(**d["leg"]),
        physics_rate_hz=d["physics_rate_hz"],
    )


def _plant_json(plant: PlantParameters) -> str:
    return json.dumps(dataclasses.asdict(plant), sort_keys=True)


def _append(ch: Channels, out: TickOutput, rig: LockstepRig) -> None:
    o = rig.orthosis
    fb = rig.io.read_feedback()
    s = out.sensed
    loop = o.loop
    values = {
        "t_s": out.t_s,
        "enabled": float(out.enabled),
        "gait_progress": out.gait_progress,
        "gait_phase": -1.0 if out.gait_phase is None else float(list(GaitPhase).index(out.gait_phase)),
        "knee_angle_rad": out.knee_angle_rad,
        "knee_velocity_rad_per_s": out.knee_velocity_rad_per_s,
        "reference_angle_rad": out.reference_angle_rad,
        "reference_velocity_rad_per_s": out.reference_velocity_rad_per_s,
        "stiffness_nm_per_rad": out.stiffness_nm_per_rad,
        "damping_nm_s_per_rad": out.damping_nm_s_per_rad,
        "desired_torque_nm": out.desired_torque_nm,
        "unlimited_desired_torque_nm": out.unlimited_desired_torque_nm,
        "measured_torque_nm": out.measured_torque_nm,
        "deflection_rad": out.deflection_rad,
        # The chain's set-point is in rad/s; the channel keeps its stored unit (the drive's rpm).
        "motor_velocity_command_rpm": rig.chain.sensing.units.setpoint_rpm(
            out.motor_velocity_command_rad_per_s
        ),
        # The drive's velocity as it reports it; the chain sees it in rad/s (drive_units.py).
        "motor_velocity_rpm": float(fb.motor_velocity_rpm),
        "current_a": out.current_a,
        "signal_finished": float(out.signal_finished),
        "sensed_motor_angle_rad": s.motor_angle_rad,
        "sensed_compensated_deflection_rad": s.compensated_deflection_rad,
        "sensed_torque_raw_nm": s.torque_raw_nm,
        "sensed_statusword": float(s.statusword),
        "fb_motor_position_counts": float(fb.motor_position_counts),
        "fb_output_position_counts": float(fb.output_position_counts),
        "fb_current_ma": float(fb.current_ma),
        "sent_rpm": float(rig.sent_rpm),
        "true_motor_angle_rad": o.motor_angle_rad,
        "true_motor_velocity_rad_per_s": o.motor_velocity_rad_per_s,
        "true_knee_angle_rad": o.knee_angle_rad,
        "true_knee_velocity_rad_per_s": o.knee_velocity_rad_per_s,
        "true_time_s": o.time_s,
        "true_spring_torque_nm": o.spring_torque_nm,
        "true_human_torque_nm": o.human_torque_nm,
        "loop_current_a": loop.current_a,
        "loop_integral_a": loop.integral_a,
        "loop_heat_a2": loop.heat_a2,
        "loop_measured_velocity_rad_per_s": loop.measured_velocity_rad_per_s,
        "loop_target_velocity_rad_per_s": loop.target_velocity_rad_per_s,
    }
    for name, v in values.items():
        ch.setdefault(name, []).append(v)


def _chirp(plant: PlantParameters) -> Channels:
    dut = LockstepDut(LockstepOptions(spring_number=3), params=plant)
    dut.apply(TrackedSignal(ChirpTorque(5.0, 0.0, 20.0, 2.0, 1)))
    ch: Channels = {}
    for _ in range(400):
        dut.step()
        _append(ch, dut.rig.last_output or _never(), dut.rig)
        sample = dut.read()
        ch.setdefault("dut_reference_torque_nm", []).append(sample.reference_torque_nm or 0.0)
        ch.setdefault("dut_motor_velocity_command_rpm", []).append(float(dut.rig.sent_rpm))
    return ch


def _never() -> TickOutput:
    raise AssertionError("the rig ran no tick")


def _rig(
    plant: PlantParameters, kind: TorqueControllerKind, orthosis: SimulatedOrthosis, *, engage: bool = False
) -> LockstepRig:
    dt = 1.0 / RATE_HZ
    sensing = TorqueSensing(SpringCalibration.published(3), RATE_HZ)
    controller = make_torque_controller(
        kind, dt, spring_number=3, stiffness_nm_per_rad=plant.spring.stiffness_compression_nm_per_rad
    )
    # The free and modes runs were recorded before the spring's engagement blend: without it they
    # still pin the arithmetic they pinned; the engage run pins the blend.
    speed = ENGAGEMENT_SPEED_RAD_PER_S if engage else None
    chain = ControlChain(sensing, controller, mode_transition_s=0.05, engagement_speed_rad_per_s=speed)
    return LockstepRig(orthosis, chain)


def _free(plant: PlantParameters) -> Channels:
    # Released at 2.05 rad, just short of the flexion stop, with a 10 N m sine that pushes into it.
    orthosis = SimulatedOrthosis(plant, _SpringDamperPatient(), knee_angle_rad=2.05)
    rig = _rig(plant, TorqueControllerKind.DOB, orthosis)
    rig.chain.set_mode(ControlMode.TORQUE_TRACKING, signal=SineTorque(10.0, 1.5, 2.0))
    rig.drive_with_chain()
    ch: Channels = {}
    for _ in range(300):
        _append(ch, rig.step(), rig)
    return ch


def _modes(plant: PlantParameters) -> Channels:
    delayed = dataclasses.replace(plant, drive=dataclasses.replace(plant.drive, setpoint_delay_s=0.0023))
    orthosis = SimulatedOrthosis(delayed, _SpringDamperPatient(), knee_angle_rad=0.3)
    rig = _rig(delayed, TorqueControllerKind.PI, orthosis)
    chain = rig.chain
    ch: Channels = {}

    def run(ticks: int) -> None:
        for _ in range(ticks):
            _append(ch, rig.step(), rig)

    chain.set_mode(
        ControlMode.FIXED_IMPEDANCE, impedance=ImpedanceParameters(40.0, 1.0), equilibrium_angle_rad=0.8
    )
    rig.drive_with_chain()
    run(100)
    chain.set_mode(ControlMode.VARIABLE_IMPEDANCE)
    run(100)
    rig.drive_velocity(450.0 * 2 * math.pi / 60)  # 450 rpm
    run(40)
    rig.power_off()
    run(20)
    chain.set_mode(ControlMode.POSITION_HOLD)
    rig.drive_with_chain()
    run(60)
    return ch


def _engage(plant: PlantParameters) -> Channels:
    # A knee at 1.2 rad engaging variable impedance about the gait reference (1.1 rad away), then a
    # fixed-impedance spring about 0.3 rad while the first blend is still under way.
    orthosis = SimulatedOrthosis(plant, _SpringDamperPatient(), knee_angle_rad=1.2)
    rig = _rig(plant, TorqueControllerKind.HINF, orthosis, engage=True)
    chain = rig.chain
    ch: Channels = {}
    chain.set_mode(ControlMode.VARIABLE_IMPEDANCE)
    rig.drive_with_chain()
    for _ in range(240):
        _append(ch, rig.step(), rig)
    chain.set_mode(
        ControlMode.FIXED_IMPEDANCE, impedance=ImpedanceParameters(20.0, 0.5), equilibrium_angle_rad=0.3
    )
    for _ in range(160):
        _append(ch, rig.step(), rig)
    return ch


def record(plant: PlantParameters) -> dict[str, npt.NDArray[np.float64]]:
    """Every channel of the four runs, as `<run>/<channel>` arrays."""
    arrays: dict[str, npt.NDArray[np.float64]] = {}
    for run_name, run in (("chirp", _chirp), ("free", _free), ("modes", _modes), ("engage", _engage)):
        for name, values in run(plant).items():
            arrays[f"{run_name}/{name}"] = np.asarray(values, dtype=np.float64)
    return arrays


def _load() -> tuple[PlantParameters, dict[str, npt.NDArray[np.float64]]]:
    with np.load(REFERENCE) as data:
        plant = _plant_from_json(str(data["plant_json"]))
        arrays = {k: np.asarray(data[k], dtype=np.float64) for k in data.files if k != "plant_json"}
    return plant, arrays


def test_the_reference_runs_exercise_their_paths() -> None:
    _plant, ref = _load()
    assert np.ptp(ref["chirp/true_spring_torque_nm"]) > 5.0  # the chirp loads the spring
    assert np.all(ref["chirp/true_knee_angle_rad"] == 0.0)  # held leg
    assert np.max(ref["free/true_knee_angle_rad"]) > default_parameters().leg.hard_stop_max_rad
    assert np.ptp(ref["free/true_human_torque_nm"]) > 0.5
    assert set(np.unique(ref["modes/enabled"])) == {0.0, 1.0}
    assert np.ptp(ref["modes/stiffness_nm_per_rad"]) > 10.0
    # The engage run starts its spring with theta_d at the knee, 1.1 rad from the gait reference.
    engaging = ref["engage/reference_angle_rad"] - ref["engage/knee_angle_rad"]
    assert abs(engaging[np.argmax(ref["engage/enabled"] > 0)]) < 0.01
    assert np.max(np.abs(engaging)) < 0.5


def test_lockstep_outputs_match_the_reference() -> None:
    plant, ref = _load()
    now = record(plant)
    assert sorted(now) == sorted(ref)
    for name, expected in ref.items():
        np.testing.assert_allclose(now[name], expected, rtol=1e-9, atol=1e-12, err_msg=name)


def test_held_patient_is_the_reference_fixture() -> None:
    # The chirp run's orthosis starts with the held patient (LockstepDut's default).
    dut = LockstepDut(LockstepOptions(spring_number=3))
    assert isinstance(dut.orthosis.patient, HeldPatient)


def _write() -> None:
    plant = default_parameters(3)
    arrays: dict[str, Any] = dict(record(plant))
    arrays["plant_json"] = np.array(_plant_json(plant))
    np.savez_compressed(REFERENCE, **arrays)
    print(f"wrote {REFERENCE} ({len(arrays) - 1} channels)")


if __name__ == "__main__":
    _write()
    sys.exit(0)
