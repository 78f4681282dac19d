"""ControllerDut: a procedure in a worker thread, ticks from another thread."""

import threading
import time

import pytest

from controller.contract.motion import VelocityStrokeMotion
from controller.errors import CalibrationError, ConfigurationError
from controller.identify.controller_dut import ControllerDut, FixtureConfirmation, fixture_behaviour
from controller.identify.dut import DutSample, FreeKnee, HeldKnee, ImposedKneeMotion, MotorVelocity
from controller.modes import PatientBehaviour


def sample(k: int) -> DutSample:
    return DutSample(float(k), k, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, None)


def test_step_waits_for_the_next_tick_and_read_returns_it() -> None:
    dut = ControllerDut(200.0, lambda f: None)
    seen: list[float] = []
    commands: list[object] = []

    def procedure() -> None:
        for k in range(5):
            dut.apply(MotorVelocity(float(k)))
            dut.step()
            seen.append(dut.read().t_s)

    worker = threading.Thread(target=procedure)
    worker.start()
    tick = 0
    while worker.is_alive() and tick < 1000:
        time.sleep(0.002)
        commands.append(dut.command)
        dut.publish(sample(tick))
        tick += 1
    worker.join(1.0)
    assert len(seen) == 5 and seen == sorted(seen) and len(set(seen)) == 5
    assert MotorVelocity(4.0) in commands


def test_abort_and_a_stalled_loop_end_the_procedure_with_a_calibration_error() -> None:
    dut = ControllerDut(200.0, lambda f: None, tick_timeout_s=0.05)
    with pytest.raises(CalibrationError, match="did not tick"):
        dut.step()
    with pytest.raises(CalibrationError, match="step"):
        dut.read()
    dut2 = ControllerDut(200.0, lambda f: None, tick_timeout_s=2.0)
    threading.Timer(0.02, dut2.abort, args=("fault estop: pressed",)).start()
    with pytest.raises(CalibrationError, match="estop"):
        dut2.step()
    with pytest.raises(CalibrationError, match="estop"):
        dut2.apply(MotorVelocity(1.0))


def test_fixture_waits_for_confirmation_or_cancellation() -> None:
    confirm = FixtureConfirmation(timeout_s=2.0)
    assert not confirm.confirm()  # nothing pending
    threading.Timer(0.05, confirm.confirm).start()
    confirm(FreeKnee())
    assert confirm.pending is None
    threading.Timer(0.05, confirm.cancel, args=("stopped",)).start()
    with pytest.raises(CalibrationError, match="stopped"):
        confirm(HeldKnee())
    confirm.reset()
    short = FixtureConfirmation(timeout_s=0.05)
    with pytest.raises(CalibrationError, match="not confirmed"):
        short(HeldKnee())


def test_fixtures_map_to_simulated_patients() -> None:
    assert fixture_behaviour(HeldKnee()) is PatientBehaviour.HELD
    assert fixture_behaviour(FreeKnee()) is PatientBehaviour.COMPLIANT
    with pytest.raises(ConfigurationError, match="imposed"):
        fixture_behaviour(ImposedKneeMotion(VelocityStrokeMotion(), "rig"))
    dut = ControllerDut(200.0, lambda f: None)
    with pytest.raises(CalibrationError, match="torque sensor"):
        dut.set_fixture(ImposedKneeMotion(VelocityStrokeMotion(), "rig"))
