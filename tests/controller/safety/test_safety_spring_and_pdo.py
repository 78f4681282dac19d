"""The spring consistency check (broken spring, leg held) and the PDO answer window of the stale check."""

from __future__ import annotations

import math

import pytest

from controller.safety import FaultCode, SafetyLimits, SafetyState
from controller.safety.limits import GEAR_RATIO, MOTOR_SIDE_INERTIA_KG_M2, MOTOR_TORQUE_CONSTANT_NM_PER_A
from controller.settings import ControllerSettings

TICK_S = 0.005
#: The simulated worm gear's efficiency (controller/plant/parameters.py, CEP 2015's 1.8 factor).
ETA = 0.55


def loading_current_a(torque_nm: float, accel_rad_per_s2: float = 0.0, eta: float = ETA) -> float:
    """Current an intact spring needs while the motor loads it: (tau / (N eta) + J_m a) / k_t."""
    return (torque_nm / (GEAR_RATIO * eta) + MOTOR_SIDE_INERTIA_KG_M2 * accel_rad_per_s2) / (
        MOTOR_TORQUE_CONSTANT_NM_PER_A
    )


def run_sine(bench, seconds: float, current_of, amplitude_nm: float = 8.0, hz: float = 1.0) -> list[str]:
    """Torque tracking of a sine on a held leg: the measured torque follows it, the motor (velocity
    proportional to d tau / dt through the spring) loads and unloads the spring every half period."""
    k_s = 105.0
    for i in range(round(seconds / TICK_S)):
        t = i * TICK_S
        w = 2.0 * math.pi * hz
        torque = amplitude_nm * math.sin(w * t)
        wheel_rad_per_s = amplitude_nm * w * math.cos(w * t) / k_s
        rpm = wheel_rad_per_s * GEAR_RATIO  # motor shaft, rad/s
        accel = -amplitude_nm * w * w * math.sin(w * t) / k_s * GEAR_RATIO
        out = bench.tick(
            measured_torque_nm=torque,
            deflection_rad=torque / k_s,
            motor_velocity_rad_per_s=rpm,
            motor_current_a=current_of(torque, accel, rpm),
        )
        if out.new_faults:
            break
    return bench.all_faults()


def test_an_intact_spring_never_trips_even_with_a_self_locking_gear(bench):
    bench.enable_and_reach_active()

    def current(torque: float, accel: float, rpm: float) -> float:
        # Loading: the gear's losses add current. Unloading: a self-locking worm needs none.
        loading = rpm * torque > 0.0
        return loading_current_a(torque, accel) if loading else 0.0

    assert run_sine(bench, 3.0, current) == []
    assert bench.supervisor.state is SafetyState.ACTIVE


def test_rotor_inertia_is_taken_out_before_comparing(bench):
    # 14 N m at 2 Hz: decelerating the rotor takes more current than the spring (sign reversed at
    # times); compared without the inertia term this intact spring would look broken.
    bench.enable_and_reach_active()
    faults = run_sine(bench, 2.0, lambda tau, a, rpm: loading_current_a(tau, a), amplitude_nm=11.0, hz=2.0)
    assert faults == []


def test_a_broken_spring_with_the_leg_held_trips_a_protective_stop(bench, limits):
    bench.enable_and_reach_active()
    assert run_sine(bench, 0.3, lambda tau, a, rpm: loading_current_a(tau, a)) == []

    # Broken: the loop still drives the deflection it asks for, but only friction and the rotor load
    # the motor (69 mA no-load current of the RE 40).
    def broken(torque: float, accel: float, rpm: float) -> float:
        return math.copysign(0.069, rpm) + MOTOR_SIDE_INERTIA_KG_M2 * accel / MOTOR_TORQUE_CONSTANT_NM_PER_A

    faults = run_sine(bench, 1.5, broken)
    assert faults == [FaultCode.SPRING_TORQUE_MISMATCH.value]
    record = bench.supervisor.active_fault
    assert record is not None and record.code is FaultCode.SPRING_TORQUE_MISMATCH
    assert record.value("samples") == limits.spring_check_samples
    assert record.value("motor_side_torque_nm") < record.value("required_nm")
    assert "broken spring" in record.message
    assert bench.supervisor.state is SafetyState.STOPPING  # protective: the torque ramps down


def test_the_mismatch_must_persist_for_the_whole_window(bench, limits):
    bench.enable_and_reach_active()
    base = {"measured_torque_nm": 6.0, "deflection_rad": 0.05, "motor_velocity_rad_per_s": 50.0}
    low = 0.05
    for _ in range(limits.spring_check_samples - 1):
        assert not bench.tick(**base, motor_current_a=low).new_faults
    # One consistent loading sample restarts the count.
    assert not bench.tick(**base, motor_current_a=loading_current_a(6.0)).new_faults
    for _ in range(limits.spring_check_samples - 1):
        assert not bench.tick(**base, motor_current_a=low).new_faults
    out = bench.tick(**base, motor_current_a=low)
    assert [r.code for r in out.new_faults] == [FaultCode.SPRING_TORQUE_MISMATCH]


@pytest.mark.parametrize(
    "overrides",
    [
        {"measured_torque_nm": 2.9},  # below the check's torque
        {"motor_velocity_rad_per_s": 9.0},  # below its speed: friction's sign is undefined at standstill
        {"motor_velocity_rad_per_s": -50.0},  # unloading: the spring drives the motor back
        {"feedback_fresh": False, "feedback_wait_s": 0.0},  # no new current reading
    ],
)
def test_not_loading_the_spring_is_never_judged(bench, limits, overrides):
    bench.enable_and_reach_active()
    base = {"measured_torque_nm": 6.0, "deflection_rad": 0.05, "motor_velocity_rad_per_s": 50.0}
    out = bench.run(0.5, **{**base, "motor_current_a": 0.0, **overrides})
    assert out.new_faults == () and bench.all_faults() == []


def test_spring_check_window_scales_with_the_loop_rate():
    slow = SafetyLimits.from_settings(ControllerSettings(loop_rate_hz=200.0))
    fast = SafetyLimits.from_settings(ControllerSettings(loop_rate_hz=1000.0))
    assert (slow.spring_check_samples, fast.spring_check_samples) == (10, 50)
    assert (slow.pdo_answer_window_s, fast.pdo_answer_window_s) == (0.0025, 0.0005)


# ----------------------------------------------------------------------------- PDO answer window


def test_a_missing_set_counts_only_once_the_drive_had_its_answer_window(bench, limits):
    bench.enable_and_reach_active()
    # Catch-up ticks that read right after their SYNC (a late tick, then the next on the grid): no
    # drive could have answered yet, so they prove nothing, however many there are.
    out = bench.run(0.5, feedback_fresh=False, feedback_wait_s=0.1 * limits.loop_period_s)
    assert out.new_faults == () and bench.all_faults() == []
    # Interleaved with judged stale ticks they neither count nor reset the count.
    for i in range(2 * (limits.max_stale_ticks + 1)):
        judged = i % 2 == 0
        wait = 0.9 * limits.loop_period_s if judged else 0.0
        out = bench.tick(feedback_fresh=False, feedback_wait_s=wait)
        if out.new_faults:
            break
    assert bench.all_faults() == [FaultCode.FEEDBACK_STALE.value]
    assert out.new_faults[0].value("stale_ticks") == limits.max_stale_ticks + 1


def test_bus_silence_on_an_on_time_loop_trips_on_the_sixth_tick(bench, limits):
    bench.enable_and_reach_active()
    for i in range(1, limits.max_stale_ticks + 1):
        assert not bench.tick(feedback_fresh=False, feedback_wait_s=0.9 * TICK_S).new_faults, i
    out = bench.tick(feedback_fresh=False, feedback_wait_s=0.9 * TICK_S)
    assert [r.code for r in out.new_faults] == [FaultCode.FEEDBACK_STALE]
    assert out.state is SafetyState.QUICK_STOP


def test_an_unknown_wait_is_judged(bench, limits):
    # The default (no SYNC time known) and NaN never excuse a missing set.
    bench.enable_and_reach_active()
    out = bench.run((limits.max_stale_ticks + 1) * TICK_S, feedback_fresh=False)
    assert [r.code for r in out.new_faults] == [FaultCode.FEEDBACK_STALE]
