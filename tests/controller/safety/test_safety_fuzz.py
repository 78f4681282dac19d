"""Whatever reaches the supervisor, what leaves it is finite and within the limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from controller.errors import CommandRejected
from controller.modes import ControlMode
from controller.safety import (
    DriveAction,
    PatientLimits,
    SafetyLimits,
    SafetyState,
    SafetySupervisor,
)
from controller.safety.states import MOVING_STATES
from controller.settings import ControllerSettings

LIMITS = SafetyLimits.from_settings(
    ControllerSettings(), PatientLimits(torque_limit_nm=6.0, knee_min_rad=0.2, knee_max_rad=1.2)
)
MOTOR_COUNTS_PER_OUTPUT_COUNT = 4096 * 150 / 2000


def assert_output_safe(out, inputs, limits=LIMITS):
    """The invariants every tick must satisfy, whatever came in."""
    torque, rpm = out.allowed_torque_nm, out.allowed_motor_velocity_rad_per_s
    assert math.isfinite(torque) and math.isfinite(rpm)
    assert abs(torque) <= limits.torque_limit_nm
    assert abs(rpm) <= limits.motor_velocity_limit_rad_per_s
    assert 0.0 <= out.torque_scale <= 1.0
    if out.state not in MOVING_STATES:
        assert torque == 0.0
    if out.drive_action is not DriveAction.RUN:
        assert rpm == 0.0
    if out.state in (SafetyState.INHIBITED, SafetyState.READY):
        assert out.drive_action is DriveAction.DISABLED
    desired, knee = inputs.desired_torque_nm, inputs.knee_angle_rad
    if torque != 0.0:
        assert math.isfinite(desired) and math.isfinite(knee)
        assert math.copysign(1.0, torque) == math.copysign(1.0, desired)
        assert abs(torque) <= abs(desired)
        # Outward torque at or beyond a range limit is zero.
        assert not (knee >= limits.knee_max_rad and torque > 0.0)
        assert not (knee <= limits.knee_min_rad and torque < 0.0)


ANY = st.floats(allow_nan=True, allow_infinity=True)


def mostly(nominal, sane, rare=ANY):
    """Usually the healthy value, often a plausible one, sometimes anything at all."""
    return st.one_of(st.just(nominal), st.just(nominal), sane, rare)


TICK = st.fixed_dictionaries(
    {
        "healthy": st.booleans(),  # sensors and links nominal; only the commands are wild
        "dt_s": st.sampled_from([0.0, 0.001, 0.005, 0.05, 0.3, 0.7]),
        "call": st.sampled_from(["none", "none", "enable", "enable", "disable", "reset", "estop"]),
        "mode": st.sampled_from(list(ControlMode)),
        "knee_angle_rad": mostly(0.7, st.floats(-3.0, 3.0)),
        "knee_velocity_rad_per_s": mostly(0.0, st.floats(-6.0, 6.0)),
        "deflection_rad": mostly(0.0, st.floats(-0.3, 0.3)),
        "measured_torque_nm": mostly(0.0, st.floats(-15.0, 15.0)),
        "motor_position_counts": mostly(0, st.integers(-(2**31), 2**31 - 1), st.integers(-5000, 5000)),
        "output_position_counts": mostly(0, st.integers(-(2**31), 2**31 - 1), st.integers(-50, 50)),
        "desired_torque_nm": st.one_of(st.floats(-30.0, 30.0), st.floats(-1e300, 1e300), ANY),
        "motor_velocity_command_rad_per_s": st.one_of(st.floats(-2e4, 2e4), st.floats(-1e300, 1e300), ANY),
        "feedback_fresh": mostly(True, st.booleans(), st.just(False)),
        "time_since_drive_heartbeat_s": mostly(0.01, st.floats(0.0, 0.5)),
        "consecutive_overruns": mostly(0, st.integers(0, 10), st.just(0)),
        "time_since_console_s": mostly(0.1, st.floats(0.0, 2.0)),
        "time_since_backend_s": mostly(0.1, st.floats(0.0, 3.0)),
        "session_active": st.booleans(),
        "enable_requested": st.booleans(),
        "drive_verified": mostly(True, st.booleans(), st.just(True)),
        "calibration_loaded": mostly(True, st.booleans(), st.just(True)),
        "emcy_codes": mostly((), st.lists(st.integers(0, 0xFFFF), max_size=2).map(tuple), st.just(())),
    }
)
FINITE_COMMANDS = {
    "desired_torque_nm": st.one_of(st.floats(-30.0, 30.0), st.floats(-1e300, 1e300)),
    "motor_velocity_command_rad_per_s": st.one_of(st.floats(-2e4, 2e4), st.floats(-1e300, 1e300)),
}
SEEN_STATES: set[SafetyState] = set()


def _plain_tick(call: str, dt_s: float) -> dict[str, object]:
    """A healthy tick of the explicit example below (its sensor values are replaced when healthy)."""
    return {
        "healthy": True, "dt_s": dt_s, "call": call, "mode": ControlMode.TORQUE_TRACKING,
        "knee_angle_rad": 0.7, "knee_velocity_rad_per_s": 0.0, "deflection_rad": 0.0,
        "measured_torque_nm": 0.0, "motor_position_counts": 0, "output_position_counts": 0,
        "desired_torque_nm": 0.0, "motor_velocity_command_rad_per_s": 0.0, "feedback_fresh": True,
        "time_since_drive_heartbeat_s": 0.01, "consecutive_overruns": 0, "time_since_console_s": 0.1,
        "time_since_backend_s": 0.1, "session_active": True, "enable_requested": False,
        "drive_verified": True, "calibration_loaded": True, "emcy_codes": (),
    }  # fmt: skip


#: Enable, ramp up to ACTIVE, stop: run on every test run. Hypothesis mixes constants from every
#: module imported so far into what it draws, so the random examples differ with the test session;
#: this one makes sure the moving states are exercised whatever the session imported.
MOVING_EXAMPLE = [
    _plain_tick("none", 0.005),
    _plain_tick("enable", 0.005),
    _plain_tick("none", 0.005),
    _plain_tick("none", 0.7),
    _plain_tick("none", 0.7),
    _plain_tick("disable", 0.005),
    _plain_tick("none", 0.05),
]


@settings(
    max_examples=100,
    deadline=None,
    derandomize=True,  # a fixed sequence of examples: the coverage check below must not flake
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@example(
    ticks=MOVING_EXAMPLE,
    commands=[{"desired_torque_nm": 2.0, "motor_velocity_command_rad_per_s": 30.0}] * 25,
    warm_up=False,
)
@given(
    ticks=st.lists(TICK, min_size=1, max_size=25),
    commands=st.lists(st.fixed_dictionaries(FINITE_COMMANDS), min_size=25, max_size=25),
    warm_up=st.booleans(),
)
def test_any_sequence_of_inputs_gives_safe_outputs(ticks, commands, warm_up, make_inputs):
    t = [0.0]
    supervisor = SafetySupervisor(LIMITS, clock=lambda: t[0])
    motor_counts, late_rpm = 0.0, 0.0
    if warm_up:  # start from ACTIVE, so that the random ticks hit a moving device
        supervisor.check(make_inputs())
        supervisor.enable()
        for _ in range(3):
            t[0] += 0.5
            out = supervisor.check(make_inputs())
        assert out.state is SafetyState.ACTIVE
    for tick in ticks:
        tick = dict(tick)
        dt_s = tick.pop("dt_s")
        t[0] += dt_s
        call = tick.pop("call")
        if tick.pop("healthy"):
            # The motor turns as last commanded (at most a jump threshold per tick), the output follows.
            step = late_rpm / (2.0 * math.pi) * 4096 * max(dt_s, 0.001)
            motor_counts += math.copysign(min(abs(step), LIMITS.motor_jump_counts - 1), step)
            tick = {
                "mode": tick["mode"],
                "enable_requested": tick["enable_requested"],
                "motor_position_counts": round(motor_counts),
                "output_position_counts": round(motor_counts / MOTOR_COUNTS_PER_OUTPUT_COUNT),
                **commands.pop(),
            }
        try:
            if call == "enable":
                supervisor.enable()
            elif call == "disable":
                supervisor.disable()
            elif call == "reset":
                supervisor.reset_fault()
            elif call == "estop":
                supervisor.emergency_stop("fuzz")
        except CommandRejected as exc:
            assert exc.reason and exc.field
        inputs = make_inputs(**tick)
        out = supervisor.check(inputs)
        assert_output_safe(out, inputs)
        SEEN_STATES.add(out.state)
        if call == "estop":
            # A compliant stop, or the quick stop of a fault latched before it.
            assert out.state in (SafetyState.STOPPED_FAULT, SafetyState.QUICK_STOP)
            assert out.allowed_torque_nm == 0.0
        late = late_rpm = supervisor.clamp_motor_velocity_command(inputs.motor_velocity_command_rad_per_s)
        assert math.isfinite(late) and abs(late) <= LIMITS.motor_velocity_limit_rad_per_s
        if out.drive_action is not DriveAction.RUN:
            assert late == 0.0


def test_the_random_sequences_reached_the_moving_states():
    """Runs after the property test (file order): its sequences must have exercised the moving states."""
    if not SEEN_STATES:
        pytest.skip("run together with test_any_sequence_of_inputs_gives_safe_outputs")
    assert {SafetyState.RAMPING_UP, SafetyState.ACTIVE, SafetyState.STOPPING} <= SEEN_STATES, SEEN_STATES


def test_ten_thousand_bad_commands(make_inputs):
    """Random commands far beyond the limits, with the knee swept past both range limits."""
    rng = np.random.default_rng(20261213)
    t = [0.0]
    supervisor = SafetySupervisor(LIMITS, clock=lambda: t[0])
    base = make_inputs(mode=ControlMode.FIXED_IMPEDANCE)
    motor_counts = 0.0
    states: set[SafetyState] = set()
    clipped = outward_zeroed = 0
    for i in range(10_000):
        t[0] += 0.005
        kind = rng.integers(0, 10)
        if rng.random() < 0.002:
            desired = float(rng.choice([math.nan, math.inf, -math.inf]))
        elif kind == 0:
            desired = float(rng.choice([1e308, -1e308]))
        elif kind < 4:
            desired = float(rng.uniform(-1e4, 1e4))
        else:
            desired = float(rng.uniform(-20.0, 20.0))
        command = float(rng.uniform(-1e5, 1e5)) if rng.random() < 0.5 else float(rng.uniform(-3000, 3000))
        # Inside the patient range plus its trip margin, so that clamping (not a fault) is exercised.
        knee = float(rng.uniform(LIMITS.knee_min_rad - 0.09, LIMITS.knee_max_rad + 0.09))
        wheel_counts = round(motor_counts)
        inputs = base._replace(
            knee_angle_rad=knee,
            desired_torque_nm=desired,
            motor_velocity_command_rad_per_s=command,
            motor_position_counts=wheel_counts,
            output_position_counts=round(wheel_counts / MOTOR_COUNTS_PER_OUTPUT_COUNT),
            enable_requested=i % 400 == 0,
        )
        out = supervisor.check(inputs)
        assert_output_safe(out, inputs)
        rpm = supervisor.clamp_motor_velocity_command(command)
        assert abs(rpm) <= LIMITS.motor_velocity_limit_rad_per_s
        motor_counts += rpm / (2.0 * math.pi) * 4096 * 0.005
        states.add(out.state)
        if out.state is SafetyState.ACTIVE and math.isfinite(desired):
            if abs(desired) > LIMITS.torque_limit_nm and out.allowed_torque_nm != 0.0:
                clipped += 1
            at_max = knee >= LIMITS.knee_max_rad and desired > 0.0
            at_min = knee <= LIMITS.knee_min_rad and desired < 0.0
            if at_max or at_min:
                assert out.allowed_torque_nm == 0.0
                outward_zeroed += 1
        if out.state in (SafetyState.STOPPED_FAULT, SafetyState.QUICK_STOP):
            supervisor.reset_fault()
    # The run really exercised the active state, the clamps and the fault path.
    assert {SafetyState.ACTIVE, SafetyState.RAMPING_UP, SafetyState.QUICK_STOP} <= states
    assert clipped > 500 and outward_zeroed > 100
