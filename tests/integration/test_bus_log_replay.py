"""A session's CAN log replayed (python-can's reader, canopen's decoding; bus_log_replay.py) gives the
samples the controller published for that session: the same set-points, velocities, currents and
knee angles, tick for tick, on each simulated drive, and `genu bus-log replay` turns it into a CSV
and the drive's velocity-loop response."""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

import pytest

from controller.device.bus_log_replay import CSV_COLUMNS, ReplayedCycle, replay_bus_log
from controller.device.drive_profile import drive_profile
from controller.identify import bus_log_cli
from controller.link.messages import CommandKind, TelemetrySample
from controller.modes import DriveKind, PatientBehaviour
from tests.integration.orthosis import TEST_SESSION, calibrate, running_orthosis

pytestmark = pytest.mark.integration

#: A torque sine with the leg held: the set-point and the motor velocity change every tick.
SINE = {"kind": "sine", "amplitude_nm": 4.0, "frequency_hz": 1.5}
RECORD_S = 3.0


@pytest.fixture(scope="module")
def calibration(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return calibrate(tmp_path_factory.mktemp("calibration"))


def _rated_current_ma() -> float:
    from controller.safety.drive_protection import drive_configuration
    from controller.safety.limits import SafetyLimits
    from controller.settings import ControllerSettings

    settings = ControllerSettings()
    return float(
        drive_configuration(settings, SafetyLimits.from_settings(settings)).continuous_current_limit_ma
    )


def _align(samples: list[TelemetrySample], cycles: list[ReplayedCycle]) -> int:
    """The cycle whose feedback the first sample read: sample k read the TPDOs answering SYNC j and
    sent the RPDO before SYNC j + 1 (the tick's own SYNC). Found by the set-points, which the sine
    makes distinct."""
    commands = [c.command.target_velocity_rpm for c in cycles]
    wanted = [round(s.motor_velocity_command_rpm) for s in samples[:50]]

    def hits(offset: int) -> int:
        return sum(
            1
            for k, w in enumerate(wanted)
            if 0 <= offset + k + 1 < len(commands) and commands[offset + k + 1] == w
        )

    best = max(range(-1, len(cycles) - len(wanted)), key=hits)
    assert hits(best) >= 0.9 * len(wanted), (
        f"no stretch of the log carries the published set-points ({hits(best)})"
    )
    return best


@pytest.mark.every_drive
def test_a_sessions_bus_log_replays_into_its_telemetry(
    tmp_path: Path, calibration: Path, drive: DriveKind
) -> None:
    logs = tmp_path / "can"
    with running_orthosis(
        tmp_path / "o", calibration, behaviour=PatientBehaviour.HELD, drive=drive,
        extra_env={"GENU_BUS_LOG_DIR": str(logs)},
    ) as o:  # fmt: skip
        o.start_console_heartbeat()
        log = Path(o.ok(CommandKind.STATUS).data["session_bus_log"])
        o.ok(CommandKind.SET_MODE, {"mode": "torque_tracking", "signal": SINE})
        o.ok(CommandKind.ENABLE)
        o.collect(1.2)  # the enable ramp
        samples = o.collect(RECORD_S)
        o.ok(CommandKind.CLOSE_SESSION, {"session": TEST_SESSION["session"]})
        o.collect(0.3)  # the session log's thread closes the file
    assert samples and all(b.seq == a.seq + 1 for a, b in itertools.pairwise(samples))
    assert not {s.fault for s in samples if s.fault}

    cycles = replay_bus_log(log, drive_profile(drive), rated_current_ma=_rated_current_ma())
    first = _align(samples, cycles)
    pairs = [
        (s, cycles[first + k], cycles[first + k + 1])
        for k, s in enumerate(samples)
        if first + k + 1 < len(cycles)
    ]
    assert len(pairs) >= len(samples) - 1
    # The set-point in the RPDO is the published one rounded to the drive's whole rpm, every tick.
    assert all(
        sent.command.target_velocity_rpm == round(s.motor_velocity_command_rpm) for s, _, sent in pairs
    )
    assert max(abs(s.motor_velocity_command_rpm) for s, _, _ in pairs) > 30.0  # the sine moved it
    # The feedback the tick read: exactly the replayed set, unless the set was late for its tick (the
    # tick then read the previous one; the replay marks a set missing only when it never came).
    same = [
        s for s, read, _ in pairs
        if s.motor_velocity_rpm == read.feedback.motor_velocity_rpm
        and s.knee_angle_rad == read.measurement.knee_angle_rad
        and s.current_a == pytest.approx(read.measurement.current_a, abs=1e-12)
    ]  # fmt: skip
    print(
        f"\n{drive.value}: {len(pairs)} ticks, {len(same)} with the replayed feedback, {len(cycles)} cycles"
    )
    assert len(same) >= 0.9 * len(pairs)
    assert len({s.motor_velocity_rpm for s in same}) > 10  # not a constant that matches by chance

    # The command line: the same cycles as CSV, and the drive's velocity loop from them.
    out = tmp_path / "replay.csv"
    argv = ["replay", str(log), "--drive", drive.value, "--csv", str(out), "--frf", "--segment-s", "1.0"]
    assert bus_log_cli.main(argv) == 0
    with out.open() as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == CSV_COLUMNS and len(rows) == len(cycles)
    assert [int(r["motor_velocity_command_rpm"]) for r in rows] == [
        c.command.target_velocity_rpm for c in cycles
    ]
