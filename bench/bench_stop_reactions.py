"""The safe state of a stop, measured: knee torque and knee motion after each fault × patient × reaction.

For each simulated patient (walking on the treadmill in transparent mode; resisting a fixed impedance
that pulls the knee to 0.6 rad; spastic under a 6 N m, 0.5 Hz torque sine that moves the leg fast
enough for the catch), each fault class and each reaction that can serve it: a real `genu sim` and
the controller (`controller.app.main`, run by bench/stop_reaction_controller.py with the reaction
table under test) as processes over python-can-remote on loopback, as in the demo. The exercise runs,
the fault is caused the way it arises, and the physics' own spring torque on the knee and knee angle
(ground truth from the simulator's status, not the controller's estimate) are sampled from the fault
on for `WATCH_S`.

Fault classes and how they are caused:
- emergency_stop: the console's stop on the link's estop socket;
- console_lost: the console's heartbeat stops, the backend's status poll goes on (the stop follows
  1 s later; watched from then);
- torque_limit: SET_LIMITS lowers the patient's torque limit to 0.1 N m (trip at 1.1 N m measured);
- knee_range: SET_LIMITS narrows the patient's knee range to end 0.15 rad short of the knee;
- feedback_stale: the drive answers every SYNC 30 ms late (the controller's commands still arrive);
- drive_emcy: the drive faults on over-current (its own reaction: power stage off);
- controller_crash: kill -9 of the controller: the drive's heartbeat consumer reacts on its own.

Reactions (controller.safety.faults.FaultReaction): quick_stop (the drive decelerates on its
quick-stop ramp and then disables), power_off (power stage off at once), protective_stop (torque
ramped to zero over 0.5 s, then the exercise's safe state: free for walking and impedance, held for
torque tracking), compliant_stop (torque zero at once, the torque loop keeps regulating zero
interaction torque). A protective or compliant stop needs a trustworthy torque estimate, so only
quick_stop and power_off are candidates for feedback_stale; drive_emcy and controller_crash leave the
reaction to the drive ("drive").

Each row: the worst of `--trials` runs (the fault caused at phases spread over the 3 s gait cycle),
peak |spring torque| before and after the fault beside the 15 N m design torque, the knee's travel
after it, and the fault that latched. A run in which another fault latched first (feedback_stale on a
loaded machine, say) is run again, up to 3 times. `--check` exits 1 if a chosen reaction leaves more
than the design torque on the knee.

    .venv/bin/python -m bench.bench_stop_reactions [--patients walker,resisting,spastic] [--trials 2]
        [--check]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.contract.orthosis import ORTHOSIS
from controller.device.sim_control import SimControlClient
from controller.device.sim_node import SimFault
from controller.link.client import LinkClient
from controller.link.endpoints import LinkEndpoints
from controller.link.messages import CommandKind, Reply
from controller.link.subscriber import TelemetrySubscriber
from controller.modes import ControlMode, PatientBehaviour
from controller.processes import free_ports, genu_argv, simulated_stack_env, start_sim, stop_in_reverse
from controller.safety.faults import REACTIONS, FaultCode, FaultReaction

TORQUE_LIMIT_NM = 10.0
KNEE_RANGE_RAD = (-0.09, 2.0)
LIMITS = {
    "torque_limit_nm": TORQUE_LIMIT_NM,
    "knee_min_rad": KNEE_RANGE_RAD[0],
    "knee_max_rad": KNEE_RANGE_RAD[1],
}
#: The device's design torque (CEP 2015 sec. 2): no stop may leave more on the knee.
DESIGN_TORQUE_NM = ORTHOSIS.design_torque_nm
#: Exercise time before the fault (after the 1 s enable ramp) and watch time after it.
RUN_S = 3.0
WATCH_S = 2.0
#: The walker's gait cycle (plant.patient.WalkerParameters): trials cause the fault across it.
GAIT_CYCLE_S = 3.0
#: Attempts per trial when another fault latched first.
ATTEMPTS = 3

Q = FaultReaction.QUICK_STOP
P = FaultReaction.PROTECTIVE_STOP
C = FaultReaction.COMPLIANT_STOP
OFF = FaultReaction.POWER_OFF


@dataclass(frozen=True)
class FaultClass:
    name: str
    code: FaultCode | None  # the supervisor's fault; None: the controller is gone
    candidates: tuple[FaultReaction | None, ...]  # None: the drive's own reaction


FAULT_CLASSES = (
    FaultClass("emergency_stop", FaultCode.EMERGENCY_STOP, (Q, OFF, P, C)),
    FaultClass("console_lost", FaultCode.CONSOLE_LOST, (Q, OFF, P, C)),
    FaultClass("torque_limit", FaultCode.TORQUE_LIMIT, (Q, OFF, P, C)),
    FaultClass("knee_range", FaultCode.KNEE_OUT_OF_PATIENT_RANGE, (Q, OFF, P, C)),
    FaultClass("feedback_stale", FaultCode.FEEDBACK_STALE, (Q, OFF)),
    FaultClass("drive_emcy", FaultCode.DRIVE_EMCY, (None,)),
    FaultClass("controller_crash", None, (None,)),
)


@dataclass(frozen=True)
class Exercise:
    patient: PatientBehaviour
    mode_args: dict[str, Any]


EXERCISES = {
    "walker": Exercise(PatientBehaviour.WALKER, {"mode": ControlMode.TRANSPARENT.value}),
    "resisting": Exercise(
        PatientBehaviour.RESISTING,
        {
            "mode": ControlMode.FIXED_IMPEDANCE.value,
            "stiffness_nm_per_rad": 15.0,
            "damping_nm_s_per_rad": 1.0,
            "equilibrium_angle_rad": 0.6,
        },
    ),
    "spastic": Exercise(
        PatientBehaviour.SPASTIC,
        {
            "mode": ControlMode.TORQUE_TRACKING.value,
            "signal": {"kind": "sine", "amplitude_nm": 6.0, "frequency_hz": 0.5},
        },
    ),
}


@dataclass(frozen=True)
class Row:
    patient: str
    fault: str
    reaction: str  # the reaction measured ("drive" when the drive alone reacts)
    chosen: bool  # the reaction faults.REACTIONS chooses for this fault
    peak_before_nm: float
    peak_after_nm: float
    knee_travel_after_rad: float
    latched: str  # the fault the controller latched first after the cause ("" none)


class _Orthosis:
    """`genu sim` and the controller with one reaction table, the link, and a ground-truth sampler."""

    def __init__(self, workdir: Path, calibration: Path, overrides: dict[str, str]) -> None:
        sim_port, control_port, *link_ports = free_ports(5)
        self.endpoints = LinkEndpoints(*(f"tcp://127.0.0.1:{p}" for p in link_ports))
        control = f"tcp://127.0.0.1:{control_port}"
        self.overrides = overrides
        self.workdir = workdir
        self.env = {
            **os.environ,
            **simulated_stack_env(
                sim_port=sim_port, endpoints=self.endpoints, calibration_dir=calibration, sim_control=control
            ),
            "GENU_TORQUE_LIMIT_NM": str(TORQUE_LIMIT_NM),
        }
        self.sim_proc = start_sim(
            log_path=workdir / "sim.log", port=sim_port, control_port=control_port,
            args=("--behaviour", "held"), env=self.env,
        ).proc  # fmt: skip
        self.controller: subprocess.Popen[bytes] | None = None
        self.link = LinkClient(self.endpoints)
        self.telemetry = TelemetrySubscriber(self.endpoints.telemetry)
        self.sim = SimControlClient(control)
        self.truth: list[tuple[float, float, float]] = []  # (unix time, spring torque, knee angle)
        self._stop = threading.Event()
        self.heartbeat = threading.Event()
        threading.Thread(target=self._sample, daemon=True).start()
        threading.Thread(target=self._console, daemon=True).start()
        self.start_controller()

    def start_controller(self) -> None:
        log = (self.workdir / "controller.log").open("ab")
        argv = [sys.executable, "-m", "bench.stop_reaction_controller", json.dumps(self.overrides)]
        self.controller = subprocess.Popen(argv, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        log.close()
        deadline = time.monotonic() + 60.0
        while not self.link.request(CommandKind.STATUS, None, timeout_s=0.5).ok:
            if self.controller.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError((self.workdir / "controller.log").read_text()[-2000:])
        self.ok(CommandKind.OPEN_SESSION, {"session": "stop-reactions", "account": "bench"})

    def kill_controller(self) -> None:
        assert self.controller is not None
        self.controller.kill()
        self.controller.wait()

    def _sample(self) -> None:
        client = SimControlClient(self.env["GENU_SIM_CONTROL_ENDPOINT"])
        while not self._stop.wait(0.004):
            try:
                st = client.status()
            except Exception:
                continue
            self.truth.append((st["unix_time_s"], st["spring_torque_nm"], st["knee_angle_rad"]))

    def _console(self) -> None:
        """The console's heartbeat while `heartbeat` is set, and the backend's own status poll always:
        a lost console alone leaves the backend talking, as the backend does (backend_lost is its own
        fault class)."""
        client = LinkClient(self.endpoints)
        try:
            while not self._stop.wait(0.2):
                client.request(CommandKind.STATUS, None, timeout_s=0.5)
                if self.heartbeat.is_set():
                    client.request(CommandKind.HEARTBEAT, None, timeout_s=0.5)
        finally:
            client.close()

    def command(self, kind: CommandKind, args: dict[str, Any] | None = None) -> Reply:
        return self.link.request(kind, args, timeout_s=2.0)

    def ok(self, kind: CommandKind, args: dict[str, Any] | None = None) -> Reply:
        reply = self.command(kind, args)
        if not reply.ok:
            raise RuntimeError(f"{kind.value} refused: {reply.reason}")
        return reply

    def ready(self) -> None:
        """Causes cleared, fault reset, limits back: the device ready for the next run."""
        self.heartbeat.set()
        self.sim.clear()
        self.command(CommandKind.DISABLE)
        # The limits first: a reset under the lowered ones would trip again at once.
        self.ok(CommandKind.SET_LIMITS, LIMITS)
        deadline = time.monotonic() + 10.0
        while True:
            self.command(CommandKind.RESET_FAULT)
            status = self.ok(CommandKind.STATUS).data
            if status["safety_state"] == "ready" and status["drive_state"] not in (
                "fault",
                "fault_reaction_active",
            ):
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f"the device did not become ready: {status}")
            time.sleep(0.1)

    def close(self) -> None:
        self._stop.set()
        self.telemetry.close()
        self.link.close()
        stop_in_reverse([self.sim_proc, self.controller])


def run_trial(
    o: _Orthosis, patient: str, fault: FaultClass, reaction: FaultReaction | None, delay_s: float
) -> Row:
    exercise = EXERCISES[patient]
    o.ready()
    o.sim.set_behaviour(exercise.patient)  # the walker starts its gait cycle now
    o.ok(CommandKind.SET_MODE, exercise.mode_args)
    for _ in range(5):  # a fault latched meanwhile (the patient moving the unpowered knee): reset
        if o.command(CommandKind.ENABLE).ok:
            break
        o.command(CommandKind.RESET_FAULT)
        time.sleep(0.2)
    else:
        raise RuntimeError(f"enable refused: {o.command(CommandKind.STATUS).data.get('fault')}")
    time.sleep(1.0 + RUN_S + delay_s)
    o.telemetry.receive(0.0)
    t_start = time.time() - RUN_S
    t_fault = time.time()
    if fault.name == "emergency_stop":
        o.link.estop("bench: stop pressed", timeout_s=1.0)
    elif fault.name == "console_lost":
        o.heartbeat.clear()
        t_fault += 1.0  # the console timeout: the stop comes then
    elif fault.name == "torque_limit":
        o.ok(CommandKind.SET_LIMITS, {**LIMITS, "torque_limit_nm": 0.1})
    elif fault.name == "knee_range":
        knee = o.truth[-1][2]
        # 0.15 rad beyond the new range (the trip margin is 0.1 rad), on whichever side there is room.
        limits = (
            {**LIMITS, "knee_max_rad": knee - 0.15}
            if knee > 0.2
            else {**LIMITS, "knee_min_rad": knee + 0.15}
        )
        o.ok(CommandKind.SET_LIMITS, limits)
    elif fault.name == "feedback_stale":
        o.sim.inject(SimFault.DELAY_FRAMES, 0.03)
    elif fault.name == "drive_emcy":
        o.sim.inject(SimFault.OVER_CURRENT)
    elif fault.name == "controller_crash":
        o.kill_controller()
    latched = ""
    end = time.monotonic() + (t_fault - time.time()) + WATCH_S
    while time.monotonic() < end:
        for sample in o.telemetry.receive(0.05):
            if sample.fault and not latched:
                latched = sample.fault
    if fault.name == "controller_crash":
        o.start_controller()
    truth = list(o.truth)
    before = [abs(tau) for t, tau, _ in truth if t_start <= t < t_fault]
    after = [(abs(tau), q) for t, tau, q in truth if t_fault <= t <= t_fault + WATCH_S]
    knees = [q for _, q in after]
    return Row(
        patient=patient,
        fault=fault.name,
        reaction=reaction.value if reaction is not None else "drive",
        chosen=reaction is None or (fault.code is not None and REACTIONS[fault.code] is reaction),
        peak_before_nm=max(before, default=math.nan),
        peak_after_nm=max((tau for tau, _ in after), default=math.nan),
        knee_travel_after_rad=(max(knees) - min(knees)) if knees else math.nan,
        latched=latched,
    )


def _worst(row: Row) -> float:
    return row.peak_after_nm if math.isfinite(row.peak_after_nm) else math.inf


def _measure(
    o: _Orthosis, patient: str, fault: FaultClass, reaction: FaultReaction | None, trials: int
) -> Row:
    """The worst of `trials` runs across the gait cycle; a run where another fault latched, again."""
    expected = fault.code.value if fault.code is not None else ""
    runs = []
    for k in range(trials):
        for _ in range(ATTEMPTS):
            row = run_trial(o, patient, fault, reaction, k * GAIT_CYCLE_S / trials)
            if row.latched == expected:
                break
            print(f"  (again: {row.latched or 'no fault'} latched, not {expected or 'none'})", flush=True)
        runs.append(row)
    row = max(runs, key=_worst)
    print(
        f"{row.patient:9s} {row.fault:16s} {row.reaction:15s} before {row.peak_before_nm:5.1f} "
        f"after {row.peak_after_nm:5.1f} N m (trials {', '.join(f'{t.peak_after_nm:.1f}' for t in runs)}), "
        f"knee travel {row.knee_travel_after_rad:.2f} rad, latched {row.latched or '-'}",
        flush=True,
    )
    return row


def table(rows: list[Row]) -> str:
    lines = [
        "| patient | fault | reaction | peak before (N m) | peak after (N m) | design (N m) "
        "| knee travel after (rad) | latched |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        reaction = f"**{row.reaction}** (chosen)" if row.chosen else row.reaction
        lines.append(
            f"| {row.patient} | {row.fault} | {reaction} | {row.peak_before_nm:.1f} "
            f"| {row.peak_after_nm:.1f} | {DESIGN_TORQUE_NM:.0f} | {row.knee_travel_after_rad:.2f} "
            f"| {row.latched or '-'} |"
        )
    return "\n".join(lines)


def _calibrate(directory: Path) -> Path:
    subprocess.run(
        genu_argv("characterize", "--quiet", "--spring", "3", "spring",
                  "--calibration-dir", str(directory), "--dwell-s", "0.3"),
        check=True, capture_output=True,
    )  # fmt: skip
    return directory


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--patients", default=",".join(EXERCISES))
    parser.add_argument("--faults", default=",".join(f.name for f in FAULT_CLASSES))
    parser.add_argument(
        "--trials", type=int, default=2, help="runs per row across the gait cycle; the worst kept"
    )
    parser.add_argument("--reactions", default="", help="only these candidate reactions (comma-separated)")
    parser.add_argument(
        "--chosen-only", action="store_true", help="only the reactions faults.REACTIONS chooses"
    )
    parser.add_argument(
        "--check", action="store_true", help="exit 1 if a chosen reaction exceeds the design torque"
    )
    args = parser.parse_args(argv)
    patients = [p for p in args.patients.split(",") if p]
    faults = [f for f in FAULT_CLASSES if f.name in args.faults.split(",")]
    # One pair of processes per reaction table: each candidate for every fault class it can serve.
    tables: list[FaultReaction | None] = [None, Q, OFF, P, C]
    if args.reactions:
        wanted = args.reactions.split(",")
        tables = [t for t in tables if (t.value if t is not None else "drive") in wanted]
    rows: dict[tuple[str, str, str], Row] = {}
    with tempfile.TemporaryDirectory(prefix="genu-stops-") as tmp:
        calibration = _calibrate(Path(tmp) / "calibration")
        for patient in patients:
            for candidate in tables:
                plan = [
                    (f, r)
                    for f in faults
                    for r in f.candidates
                    if (r is None and candidate is None) or (r is not None and r is candidate)
                    if not args.chosen_only or r is None or (f.code is not None and REACTIONS[f.code] is r)
                ]
                plan.sort(key=lambda fr: fr[0].name == "controller_crash")  # the crash last
                if not plan:
                    continue
                overrides = {f.code.value: r.value for f, r in plan if f.code is not None and r is not None}
                workdir = Path(tmp) / f"{patient}-{candidate.value if candidate else 'drive'}"
                workdir.mkdir()
                o = _Orthosis(workdir, calibration, overrides)
                try:
                    for fault, reaction in plan:
                        row = _measure(o, patient, fault, reaction, args.trials)
                        rows[(patient, fault.name, row.reaction)] = row
                finally:
                    o.close()
    order = {f.name: i for i, f in enumerate(FAULT_CLASSES)}
    reaction_order = {
        r: i for i, r in enumerate(["quick_stop", "power_off", "protective_stop", "compliant_stop", "drive"])
    }
    ordered = sorted(
        rows.values(), key=lambda r: (patients.index(r.patient), order[r.fault], reaction_order[r.reaction])
    )
    print()
    print(table(ordered))
    unsafe = [r for r in ordered if r.chosen and not r.peak_after_nm <= DESIGN_TORQUE_NM]
    for r in unsafe:
        print(
            f"UNSAFE: {r.patient} {r.fault} {r.reaction}: {r.peak_after_nm:.1f} N m > {DESIGN_TORQUE_NM} N m"
        )
    return 1 if (args.check and unsafe) else 0


if __name__ == "__main__":
    sys.exit(main())
