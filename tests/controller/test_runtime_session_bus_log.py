"""Each session's CAN frames in a file of its own: OPEN_SESSION opens it, CLOSE_SESSION closes it
(controller/device/bus_log.py SessionBusLog), on a running controller against the simulated EPOS
in-process (the rig of the design-gate tests); python-can's reader reads the files back."""

from __future__ import annotations

import time
from pathlib import Path

import can

from controller.device.bus_log import BusLog, BusLogFormat, SessionBusLog
from controller.link.messages import CommandKind
from tests.controller.safety.test_enable_design_gate import rig

#: SYNC, RPDO1 (controlword, set-point), TPDO1 and TPDO2 of node 1.
CYCLIC_IDS = {0x080, 0x201, 0x181, 0x281}
#: How far a file's first and last frames may lie from OPEN_SESSION and CLOSE_SESSION on a loaded
#: machine (the log's threads wait for the processor); the sessions last 1 s and 0.5 s.
SLACK_S = 0.4


def _session(r: object, session_id: str, seconds: float) -> tuple[float, float, str]:
    """Open `session_id`, let the loop run, close it; (opened, closed) wall times and the file named."""
    command = r.command  # type: ignore[attr-defined]
    t_open = time.time()
    reply = command(CommandKind.OPEN_SESSION, {"session": session_id, "account": "tests"})
    assert reply.ok, reply.reason
    path = str(reply.data["session_bus_log"])
    assert command(CommandKind.STATUS).data["session_bus_log"] == path
    time.sleep(seconds)
    assert command(CommandKind.CLOSE_SESSION, {"session": session_id}).ok
    t_close = time.time()
    assert command(CommandKind.STATUS).data["session_bus_log"] == ""
    return t_open, t_close, path


def test_each_session_has_its_own_bus_log_with_its_sync_and_pdo_frames(tmp_path: Path) -> None:
    with rig(200.0) as r:
        assert r.command(CommandKind.CLOSE_SESSION, {"session": "rig"}).ok  # opened before the log
        runtime = r.runtime
        sessions = SessionBusLog(tmp_path, BusLogFormat.BLF)
        run_log = BusLog(runtime.drive._settings, tmp_path / "can-run.blf", sessions=sessions)  # type: ignore[attr-defined]
        run_log.start()
        runtime.session_bus_log = sessions
        try:
            first = _session(r, "session-41", 1.0)
            time.sleep(0.5)  # between sessions: in the run's log only
            second = _session(r, "session-42", 0.5)
            sessions.wait_idle()
        finally:
            run_log.stop()
    assert Path(first[2]).name.startswith("can-session-session-41-") and first[2].endswith(".blf")
    assert Path(second[2]).name.startswith("can-session-session-42-")
    run_frames = list(can.LogReader(str(tmp_path / "can-run.blf")))
    for t_open, t_close, path in (first, second):
        frames = list(can.LogReader(path))
        ids = {msg.arbitration_id for msg in frames}
        assert ids >= CYCLIC_IDS, ids
        # Only this session's frames: none after its CLOSE_SESSION, none long before its OPEN_SESSION
        # (a frame sent just before it may still be on its way to the log when the file opens),
        assert abs(frames[0].timestamp - t_open) < SLACK_S and frames[-1].timestamp <= t_close
        # and all of them from the moment the file opened (the worker, a few ms after OPEN_SESSION).
        assert t_close - frames[-1].timestamp < SLACK_S
        # The same frames as the run's log over that span, one for one: a slice of the same bus
        # (found near the first frame's time; BLF rounds each file's times on its own start).
        ours = [(m.arbitration_id, bytes(m.data)) for m in frames]
        everything = [(m.arbitration_id, bytes(m.data)) for m in run_frames]
        starts = [i for i, m in enumerate(run_frames) if abs(m.timestamp - frames[0].timestamp) < 1e-3]
        assert any(everything[i : i + len(ours)] == ours for i in starts), "not a slice of the run's log"
        assert sum(m.arbitration_id == 0x080 for m in frames) > 20  # the loop ran: SYNCs went out
    between = [m for m in run_frames if first[1] < m.timestamp < second[0] and m.arbitration_id == 0x080]
    assert between  # the run log goes on between sessions, the session logs do not
