"""What CALIBRATE, START_TEST and ASSESS share: a procedure on a worker, ended by a fault or a stop of
the session, and the host free only once the worker has ended and the drive has stopped."""

from __future__ import annotations

import threading
import time

from controller.control.chain import ControlChain, TickOutput
from controller.control.sensing import SpringCalibration, TorqueSensing
from controller.control.torque import make_torque_controller
from controller.device.drive_io import DriveFeedback
from controller.errors import GenuError
from controller.identify.controller_dut import ControllerDut
from controller.identify.procedure_host import ProcedureHost
from controller.modes import TorqueControllerKind

RATE_HZ = 200.0


class Host(ProcedureHost):
    """A procedure that waits until it is aborted, or until the test lets it end."""

    def __init__(self) -> None:
        super().__init__(RATE_HZ, name="probe", what="probe")
        self.finish = threading.Event()
        self.cancelled: list[str] = []
        self.ended_with: list[str] = []

    def start(self) -> None:
        dut = ControllerDut(RATE_HZ, lambda _fixture: None)
        self._launch(dut, lambda: self._work(dut))

    def _aborted(self, reason: str) -> None:
        self.cancelled.append(reason)

    def _work(self, dut: ControllerDut) -> None:
        try:
            while not self.finish.is_set():
                dut.step()
            self.ended_with.append("finished")
        except GenuError as exc:
            self.ended_with.append(str(exc))

    def tick(self, out: TickOutput, feedback: DriveFeedback, *, fault: str | None, moving: bool) -> bool:
        return self._tick_ends_procedure(out, feedback, 0.0, fault, moving)


def _tick() -> tuple[TickOutput, DriveFeedback]:
    chain = ControlChain(
        TorqueSensing(SpringCalibration.published(3), RATE_HZ),
        make_torque_controller(TorqueControllerKind.HINF, 1.0 / RATE_HZ),
    )
    feedback = DriveFeedback(0x0637, 0, 0, 0, 0, 0.0)
    return chain.tick(chain.sensing.units.measurement(feedback), 0.0), feedback


def _until_done(host: Host, out: TickOutput, feedback: DriveFeedback, *, moving: bool) -> int:
    for k in range(2000):
        if host.tick(out, feedback, fault=None, moving=moving):
            return k
        time.sleep(0.001)  # the worker takes the tick
    raise AssertionError("the host never ended")


def test_a_stop_of_the_session_aborts_the_procedure_with_its_name() -> None:
    out, feedback = _tick()
    host = Host()
    host.start()
    assert host.active
    assert not host.tick(out, feedback, fault=None, moving=True)
    _until_done(host, out, feedback, moving=False)  # the drive stopped under the procedure
    assert host.cancelled == ["the session stopped during the probe"]
    assert host.ended_with and "the session stopped during the probe" in host.ended_with[0]
    assert not host.active


def test_a_fault_aborts_and_the_host_waits_for_the_drive_to_stop() -> None:
    out, feedback = _tick()
    host = Host()
    host.start()
    assert not host.tick(out, feedback, fault="fault estop: pressed", moving=True)
    deadline = time.monotonic() + 5.0
    while not host.ended_with and time.monotonic() < deadline:
        time.sleep(0.001)
    time.sleep(0.05)
    for _ in range(50):  # the worker has ended, but the drive still moves: not free yet
        assert not host.tick(out, feedback, fault=None, moving=True)
    assert host.active and host.cancelled == ["fault estop: pressed"]
    assert host.ended_with == ["fault estop: pressed"]
    assert host.tick(out, feedback, fault=None, moving=False)  # stopped: free at this tick
    assert not host.active


def test_a_procedure_that_ends_frees_the_host_once_and_keeps_nothing_aborted() -> None:
    out, feedback = _tick()
    host = Host()
    host.start()
    host.finish.set()
    _until_done(host, out, feedback, moving=False)
    assert host.ended_with == ["finished"] and host.cancelled == []
    assert not host.tick(out, feedback, fault=None, moving=False)  # once
    assert not host.active
