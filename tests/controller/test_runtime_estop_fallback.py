"""The emergency stop reaches the drive even when no control tick runs.

The stop is compliant (the torque loop regulates zero torque from the next tick), so the link's estop
thread waits a couple of loop periods for that tick; if the loop thread is stuck it sends the drive's
quick stop itself, and the stop latches as a quick stop once the loop runs again.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from controller.link.messages import CommandKind
from controller.safety.faults import FaultCode, FaultReaction
from tests.controller.safety.test_enable_design_gate import rig


def test_a_stuck_loop_still_gets_the_drives_quick_stop_from_the_estop_thread() -> None:
    with rig(200.0) as r:
        runtime = r.runtime
        quick_stops: list[float] = []
        real_quick_stop = runtime.drive.quick_stop_now

        def spy() -> None:
            quick_stops.append(time.monotonic())
            real_quick_stop()

        runtime.drive.quick_stop_now = spy  # type: ignore[method-assign]
        release = threading.Event()
        stuck = threading.Event()
        real_poll = runtime.link.poll

        def stuck_poll(handler: Any) -> int:
            stuck.set()
            release.wait(5.0)
            return real_poll(handler)

        runtime.link.poll = stuck_poll  # type: ignore[method-assign]
        assert stuck.wait(2.0)
        t0 = time.monotonic()
        runtime.emergency_stop("stuck loop")  # as the link's estop thread calls it
        assert len(quick_stops) == 1, "no quick stop reached the drive"
        assert quick_stops[0] - t0 < 0.5
        runtime.link.poll = real_poll  # type: ignore[method-assign]
        release.set()
        end = time.monotonic() + 5.0
        while runtime.supervisor.active_fault is None and time.monotonic() < end:
            time.sleep(0.01)
        fault = runtime.supervisor.active_fault
        assert fault is not None and fault.code is FaultCode.EMERGENCY_STOP
        # The supervisor agrees with the drive: not a compliant stop the drive never ran.
        assert fault.reaction is FaultReaction.QUICK_STOP
        assert r.command(CommandKind.STATUS).data["safety_state"] == "quick_stop"


def test_a_ticking_loop_applies_the_compliant_stop_without_the_quick_stop() -> None:
    with rig(200.0) as r:
        runtime = r.runtime
        quick_stops: list[float] = []
        runtime.drive.quick_stop_now = lambda: quick_stops.append(0.0)  # type: ignore[method-assign]
        before = runtime.supervisor.checks
        runtime.emergency_stop("ticking loop")
        # It returned after the tick that applied the stop.
        assert runtime.supervisor.checks > before and not runtime.supervisor.estop_pending
        fault = runtime.supervisor.active_fault
        if quick_stops:  # a tick missed by more than two periods on a loaded machine: the fallback
            assert fault is not None and fault.reaction is FaultReaction.QUICK_STOP
        else:
            assert fault is not None and fault.reaction is FaultReaction.COMPLIANT_STOP
            assert r.command(CommandKind.STATUS).data["safety_state"] == "stopped_fault"


def test_a_procedures_own_velocity_gives_way_to_the_compliant_stop() -> None:
    with rig(200.0) as r:
        runtime = r.runtime
        assert r.command(CommandKind.HEARTBEAT, {"source": "console"}).ok
        assert r.enable().ok
        time.sleep(0.1)
        assert r.command(CommandKind.STATUS).data["safety_state"] in ("ramping_up", "active")
        # A procedure asking for its own motor velocity (as calibration and tests do).
        procedure_rpm = 777.0
        runtime.calibration.before_tick = lambda chain: procedure_rpm  # type: ignore[method-assign]
        runtime.emergency_stop("stop during a procedure")
        time.sleep(0.1)
        sample, out = runtime.last_sample, runtime.last_output
        assert sample is not None and out is not None
        assert sample.fault == "emergency_stop"
        # The drive gets the chain's zero-torque loop, not the procedure's velocity.
        assert abs(sample.motor_velocity_command_rpm) < 100.0, sample.motor_velocity_command_rpm
