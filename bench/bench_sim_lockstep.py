"""Lockstep simulation speed, and the simulator's figures beside the papers'.

Speed: simulated seconds per wall-clock second of the one lockstep path (controller.sim.chain_rig
`LockstepRig`: LockstepDriveIO SYNC, the controller's ControlChain at 200 Hz tracking the CEP 2015
chirp with the published K(z), the simulated orthosis at 1 kHz), against the 200x target; the same
per second of this process's CPU time (what a shared machine does not take away); through the
identification procedures' device under test (`LockstepDut`: + its per-tick sample and the ground
truth); and of the physics alone. The per-tick cost of each stage (SYNC and feedback latch, chain
tick, physics) is measured in CPU time by running that stage alone in the same state. With
`seconds` >= 10 the calibration experiments also run (CEP 2015 Fig. 14 bandwidths and Fig. 19 rms
errors, anchored on the published values); they take a few seconds. The machine may be shared:
wall-clock speed figures are noisy.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from controller.control.torque_signals import ChirpTorque
from controller.device.drive_io import DriveCommand, DriveFeedback
from controller.identify.dut import TrackedSignal
from controller.identify.experiments import chirp_bandwidth, sine_tracking
from controller.identify.lockstep_dut import LockstepDut
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.plant.patient import HeldPatient
from controller.sim.lockstep import CW_ENABLE_OPERATION, SimulatedClock, run_lockstep

Figure = dict[str, Any]
Clock = Callable[[], float]

BENCH = "sim"
RATE_HZ = 200.0
SPEED_TARGET_X = 200.0
REPEATS = 3
CALIBRATION_MIN_SECONDS = 10.0
PAPER_BANDWIDTH_HZ = {1: 6.8, 2: 8.5, 3: 9.6}  # CEP 2015 sec. 4.3.1
PAPER_RMS_HELD_NM = 0.1  # CEP 2015 sec. 5.1
PAPER_RMS_MOVING_NM = 1.06


def _chirp_dut() -> LockstepDut:
    dut = LockstepDut()
    dut.apply(TrackedSignal(ChirpTorque()))
    return dut


def _speed(step: Callable[[], object], seconds: float, clock: Clock) -> float:
    ticks = round(seconds * RATE_HZ)
    start = clock()
    for _ in range(ticks):
        step()
    return ticks / RATE_HZ / (clock() - start)


def _rig_run(seconds: float, clock: Clock = time.perf_counter) -> float:
    return _speed(_chirp_dut().rig.step, seconds, clock)


def _rig_cpu_run(seconds: float) -> float:
    return _rig_run(seconds, time.thread_time)


def _dut_run(seconds: float) -> float:
    return _speed(_chirp_dut().step, seconds, time.perf_counter)


def _physics_run(seconds: float) -> float:
    orthosis = SimulatedOrthosis(default_parameters(3), HeldPatient())
    command = DriveCommand(CW_ENABLE_OPERATION, 300)

    def tick(_: DriveFeedback) -> DriveCommand:
        return command

    start = time.perf_counter()
    run = run_lockstep(tick, orthosis, RATE_HZ, seconds, SimulatedClock())
    return run.simulated_s / (time.perf_counter() - start)


def _best_of(runs: int, measure: Callable[[float], float], seconds: float) -> float:
    """Best of a few runs: on a shared machine the fastest run is the least disturbed one."""
    measure(min(seconds, 0.2))  # warm-up: first calls, allocator
    return max(measure(seconds) for _ in range(runs))


def _stage_costs_us(ticks: int = 2000) -> dict[str, float]:
    """CPU time per tick of each stage of `LockstepRig.step`, each run alone on a chirp run's state."""
    dut = _chirp_dut()
    rig = dut.rig
    for _ in range(400):  # into the sweep
        rig.step()
    io, chain, orthosis, dt = rig.io, rig.chain, rig.orthosis, rig.dt_s
    feedback = chain.sensing.units.measurement(io.read_feedback())
    t0 = rig.clock.now_s()

    def cost(stage: Callable[[int], object]) -> float:
        best = float("inf")
        for _ in range(REPEATS):
            start = time.thread_time()
            for k in range(ticks):
                stage(k)
            best = min(best, (time.thread_time() - start) / ticks)
        return best * 1e6

    return {
        "sync": cost(lambda _: io.sync()),
        "chain_tick": cost(lambda k: chain.tick(feedback, t0 + k * dt)),
        "physics": cost(lambda _: orthosis.step(dt)),
        "rig_step": cost(lambda _: rig.step()),
    }


def run(seconds: float) -> list[Figure]:
    physics_hz = default_parameters().physics_rate_hz
    path = (
        f"LockstepRig: ControlChain (published K(z), torque sensing, chirp) at {RATE_HZ:.0f} Hz, "
        f"physics at {physics_hz:.0f} Hz, {seconds:g} s simulated, best of {REPEATS}"
    )
    figures: list[Figure] = [
        {
            "bench": BENCH,
            "figure": "lockstep_speed_x_realtime",
            "value": round(_best_of(REPEATS, _rig_run, seconds), 1),
            "unit": "x",
            "condition": path + ", wall clock",
            "anchor": "target",
            "anchor_value": SPEED_TARGET_X,
        },
        {
            "bench": BENCH,
            "figure": "lockstep_speed_cpu_x_realtime",
            "value": round(_best_of(REPEATS, _rig_cpu_run, seconds), 1),
            "unit": "x",
            "condition": path + ", per second of this process's CPU time",
            "anchor": "target",
            "anchor_value": SPEED_TARGET_X,
        },
        {
            "bench": BENCH,
            "figure": "lockstep_dut_speed_x_realtime",
            "value": round(_best_of(REPEATS, _dut_run, seconds), 1),
            "unit": "x",
            "condition": "the same through LockstepDut (identification procedures: + DutSample and "
            f"ground-truth torque per tick), wall clock, best of {REPEATS}",
            "anchor": "target",
            "anchor_value": SPEED_TARGET_X,
        },
        {
            "bench": BENCH,
            "figure": "lockstep_physics_only_x_realtime",
            "value": round(_best_of(REPEATS, _physics_run, seconds), 1),
            "unit": "x",
            "condition": f"constant command, LockstepDriveIO + physics at {physics_hz:.0f} Hz, "
            f"{seconds:g} s simulated, best of {REPEATS}",
            "anchor": "target",
            "anchor_value": SPEED_TARGET_X,
        },
    ]
    budget_us = 1e6 / RATE_HZ / SPEED_TARGET_X
    for stage, us in _stage_costs_us(max(200, round(seconds * RATE_HZ))).items():
        figures.append(
            {
                "bench": BENCH,
                "figure": f"lockstep_{stage}_cpu_us",
                "value": round(us, 2),
                "unit": "us",
                "condition": f"CPU time per tick, this stage run alone (chirp run state), best of {REPEATS}",
                "anchor": "per-tick budget of the 200x target",
                "anchor_value": budget_us,
            }
        )
    if seconds < CALIBRATION_MIN_SECONDS:
        return figures
    params = default_parameters()
    for spring, paper in PAPER_BANDWIDTH_HZ.items():
        result = chirp_bandwidth(spring, params)
        figures.append(
            {
                "bench": BENCH,
                "figure": f"torque_bandwidth_spring{spring}_hz",
                "value": round(result.bandwidth_hz, 2),
                "unit": "Hz",
                "condition": "leg held, chirp 5 N m 0-20-0 Hz in 20 s x4, H1, -3 dB, "
                "published K(s) at 200 Hz",
                "anchor": "CEP 2015 sec. 4.3.1",
                "anchor_value": paper,
            }
        )
    for held, paper in ((True, PAPER_RMS_HELD_NM), (False, PAPER_RMS_MOVING_NM)):
        tracking = sine_tracking(3, params, leg_held=held)
        figures.append(
            {
                "bench": BENCH,
                "figure": f"torque_tracking_rms_{'held' if held else 'moving'}_nm",
                "value": round(tracking.rms_error_nm, 3),
                "unit": "N m",
                "condition": "6 N m 0.1 Hz sine, spring 3, "
                + ("leg held still" if held else "seated relaxed leg moved by the torque"),
                "anchor": "CEP 2015 sec. 5.1 (Fig. 19)",
                "anchor_value": paper,
            }
        )
    return figures
