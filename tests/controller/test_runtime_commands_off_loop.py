"""Commands whose work could stall the control loop hand it to what was prepared before the loop
(issue 4): no thread is started on the loop thread (CALIBRATE, START_TEST) and no least-squares
problem is solved there (SET_TORQUE_CONTROLLER's bumpless start)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest

from controller.link.messages import CommandKind, Reply
from controller.modes import TorqueControllerKind
from tests.controller.safety.test_enable_design_gate import Rig, rig


@contextmanager
def on_the_loop_thread(r: Rig) -> Iterator[dict[str, Any]]:
    """Notes the loop thread (from the command handler) and what it starts and solves."""
    seen: dict[str, Any] = {"loop": None, "starts": [], "lstsq": 0}
    dispatch = r.runtime._dispatch
    start = threading.Thread.start
    lstsq = np.linalg.lstsq

    def noting_dispatch(kind: CommandKind, args: dict[str, Any], now: float) -> Reply:
        seen["loop"] = threading.current_thread()
        return dispatch(kind, args, now)

    def noting_start(thread: threading.Thread) -> None:
        if threading.current_thread() is seen["loop"]:
            seen["starts"].append(thread.name)
        start(thread)

    def noting_lstsq(*args: Any, **kwargs: Any) -> Any:
        if threading.current_thread() is seen["loop"]:
            seen["lstsq"] += 1
        return lstsq(*args, **kwargs)

    r.runtime._dispatch = noting_dispatch  # type: ignore[method-assign]
    threading.Thread.start = noting_start  # type: ignore[method-assign]
    np.linalg.lstsq = noting_lstsq
    try:
        r.command(CommandKind.STATUS)
        yield seen
    finally:
        threading.Thread.start = start  # type: ignore[method-assign]
        np.linalg.lstsq = lstsq
        r.runtime._dispatch = dispatch  # type: ignore[method-assign]


def _wait(r: Rig, key: str) -> dict[str, Any]:
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        status: dict[str, Any] = r.command(CommandKind.STATUS).data[key]
        if status["state"] != "running":
            return status
        time.sleep(0.05)
    raise AssertionError(f"{key} still running")


@pytest.mark.parametrize(
    ("kind", "args", "key"),
    [
        (CommandKind.CALIBRATE, {"procedure": "backlash"}, "calibration"),
        (CommandKind.START_TEST, {"test": "motor_impedance"}, "characterization"),
    ],
)
def test_a_procedure_starts_without_starting_a_thread_on_the_loop(
    kind: CommandKind, args: dict[str, Any], key: str
) -> None:
    with rig(200.0) as r:
        host = r.runtime.calibration if key == "calibration" else r.runtime.characterization
        worker = host._worker.thread
        ran_on: list[threading.Thread] = []
        work = host._work

        def noting_work(*a: Any) -> None:
            ran_on.append(threading.current_thread())
            work(*a)

        host._work = noting_work  # type: ignore[method-assign]
        with on_the_loop_thread(r) as seen:
            reply = r.command(kind, args)
            assert reply.ok, reply.reason
            assert reply.data[key]["state"] == "running"
            r.command(CommandKind.STOP)  # ends it (no console heartbeat here either)
            status = _wait(r, key)
        assert seen["loop"] is not None
        assert seen["starts"] == [], f"threads started on the loop thread: {seen['starts']}"
        assert ran_on == [worker]  # the worker that was started with the runtime, before the loop
        assert status["state"] == "failed"
        # The worker serves the next one too (once the loop has collected the ended procedure).
        end = time.monotonic() + 2.0
        while not (again := r.command(kind, args)).ok and time.monotonic() < end:
            time.sleep(0.02)
        assert again.ok, again.reason
        assert worker.is_alive()


def test_switching_controllers_solves_nothing_on_the_loop_thread() -> None:
    with rig(200.0) as r:
        with on_the_loop_thread(r) as seen:
            for kind in (*TorqueControllerKind, TorqueControllerKind.HINF):
                reply = r.command(CommandKind.SET_TORQUE_CONTROLLER, {"kind": kind.value})
                assert reply.ok, reply.reason
                assert r.runtime.chain.torque_controller.kind is kind
        assert seen["lstsq"] == 0
