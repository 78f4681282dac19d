import pytest

from controller.device.drive_io import DriveCommand, DriveFeedback, DriveIO
from controller.errors import ConfigurationError
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.patient import HeldPatient
from controller.sim.lockstep import (
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    SW_FAULT,
    SW_OPERATION_ENABLED,
    SW_QUICK_STOP_ACTIVE,
    LockstepDriveIO,
    SimulatedClock,
    run_lockstep,
)

RPM_PER_RAD_S = 60 / (2 * 3.141592653589793)


def make() -> tuple[SimulatedOrthosis, SimulatedClock, LockstepDriveIO]:
    o = SimulatedOrthosis(patient=HeldPatient())
    clock = SimulatedClock()
    return o, clock, LockstepDriveIO(o, clock)


def test_is_a_drive_io_with_raw_integer_units() -> None:
    _o, _clock, io = make()
    drive: DriveIO = io
    fb = drive.read_feedback()
    assert isinstance(fb, DriveFeedback)
    for v in (fb.motor_position_counts, fb.motor_velocity_rpm, fb.output_position_counts, fb.current_ma):
        assert isinstance(v, int)


def test_command_takes_effect_at_the_next_sync() -> None:
    o, _clock, io = make()
    io.write_command(DriveCommand(CW_ENABLE_OPERATION, 1200))
    assert o.loop.target_velocity_rad_per_s == 0.0  # queued, not applied
    io.sync()
    assert o.loop.target_velocity_rad_per_s * RPM_PER_RAD_S == pytest.approx(1200.0)
    assert io.read_feedback().statusword == SW_OPERATION_ENABLED


def test_one_tick_transport_delay_in_a_run() -> None:
    """A step in the command computed from the feedback of tick k moves the motor from tick k+1 on."""
    o, clock, io = make()
    seen: list[int] = []

    def tick(fb: DriveFeedback) -> DriveCommand:
        seen.append(fb.motor_position_counts)
        return DriveCommand(CW_ENABLE_OPERATION, 3000 if len(seen) >= 3 else 0)

    run_lockstep(tick, o, 200.0, 6 / 200.0, clock, io=io)
    # Command first non-zero at tick index 2, applied at SYNC 3, seen in the feedback of SYNC 4.
    assert seen[:4] == [0, 0, 0, 0]
    assert seen[4] > 0


def test_clock_and_tick_count() -> None:
    o, clock, io = make()
    times: list[float] = []

    def tick(fb: DriveFeedback) -> DriveCommand:
        times.append(fb.timestamp_s)
        return DriveCommand(CW_ENABLE_OPERATION, 0)

    run = run_lockstep(tick, o, 500.0, 0.1, clock, io=io)
    assert run.ticks == 50
    assert times[0] == 0.0
    assert times[-1] == pytest.approx(49 / 500.0)
    assert clock.now_s() == pytest.approx(0.1)
    assert o.time_s == pytest.approx(0.1)


def test_quick_stop_and_shutdown() -> None:
    o, _clock, io = make()
    io.write_command(DriveCommand(CW_ENABLE_OPERATION, 500))
    io.sync()
    io.write_command(DriveCommand(CW_QUICK_STOP, 500))
    io.sync()
    assert io.read_feedback().statusword == SW_QUICK_STOP_ACTIVE
    assert o.powered and o.loop.target_velocity_rad_per_s == 0.0
    io.write_command(DriveCommand(CW_SHUTDOWN, 500))
    io.sync()
    assert not o.powered


def test_overcurrent_latches_a_fault_until_reset() -> None:
    o, _clock, io = make()
    io.write_command(DriveCommand(CW_ENABLE_OPERATION, 100))
    io.sync()
    o.force_overcurrent()
    io.sync()
    assert io.read_feedback().statusword == SW_FAULT
    assert not o.powered
    io.write_command(DriveCommand(CW_FAULT_RESET, 0))
    io.sync()
    assert io.read_feedback().statusword == SW_FAULT  # the cause is still there
    o.clear_faults()
    io.sync()
    assert io.read_feedback().statusword != SW_FAULT


def test_bad_run_refused() -> None:
    o, clock, io = make()
    with pytest.raises(ConfigurationError, match="rate_hz"):
        run_lockstep(lambda fb: DriveCommand(0, 0), o, 0.0, 1.0, clock)
    with pytest.raises(ConfigurationError, match="duration_s"):
        run_lockstep(lambda fb: DriveCommand(0, 0), o, 200.0, float("nan"), clock)
    with pytest.raises(ConfigurationError, match="io"):
        run_lockstep(lambda fb: DriveCommand(0, 0), o, 200.0, 1.0, SimulatedClock(), io=io)


def test_write_setpoint_is_write_command_without_the_record() -> None:
    """The rig's record-free write gives the same drive state and feedback as a DriveCommand."""
    runs = []
    for use_record in (True, False):
        o, clock, io = make()
        latched = []
        for k in range(40):
            cw = CW_ENABLE_OPERATION if k < 30 else CW_SHUTDOWN
            rpm = 9000 if k < 10 else -1500  # 9000 is clamped to the EPOS range
            if use_record:
                io.write_command(DriveCommand(cw, rpm))
            else:
                io.write_setpoint(cw, rpm)
            io.sync()
            latched.append((io.read_feedback(), o.loop.target_velocity_rad_per_s))
            o.step(0.005)
            clock.advance(0.005)
        runs.append(latched)
    assert runs[0] == runs[1]
    assert runs[0][0][1] * RPM_PER_RAD_S == pytest.approx(8200.0)  # clamped to the EPOS range
    assert runs[0][-1][0].statusword != SW_OPERATION_ENABLED


def test_non_finite_set_point_refused_when_written() -> None:
    _o, _clock, io = make()
    with pytest.raises(ConfigurationError, match="target velocity"):
        io.write_command(DriveCommand(CW_ENABLE_OPERATION, float("nan")))  # type: ignore[arg-type]
