"""The experiments are the controller's torque-tracking mode on the one lockstep path."""

import math

import pytest

from controller.control.torque_signals import ChirpTorque, SineTorque
from controller.errors import ConfigurationError
from controller.identify.dut import HeldKnee, TrackedSignal, run_for
from controller.identify.experiments import chirp_bandwidth, sine_tracking
from controller.identify.lockstep_dut import LockstepDut
from controller.modes import ControlMode


def test_the_chain_tracks_the_generator_itself_from_when_it_is_applied() -> None:
    dut = LockstepDut()
    dut.set_fixture(HeldKnee())
    run_for(dut, 0.1)
    chirp = ChirpTorque(5.0, 0.0, 20.0, 20.0, 1)
    dut.apply(TrackedSignal(chirp))
    samples = run_for(dut, 1.0)
    assert dut.chain.mode is ControlMode.TORQUE_TRACKING
    t0 = samples[0].t_s
    for s in samples:
        assert s.desired_torque_nm == pytest.approx(chirp.value(s.t_s - t0), abs=1e-9)
    # Re-applying the same command does not restart the generator.
    dut.apply(TrackedSignal(chirp))
    s = run_for(dut, 0.05)[-1]
    assert s.desired_torque_nm == pytest.approx(chirp.value(s.t_s - t0), abs=1e-9)


def test_physical_scaling_of_the_published_k_is_unstable_at_200_hz() -> None:
    from controller.control.torque import VelocityCommandScaling

    result = sine_tracking(3, leg_held=True, cycles=1, scaling=VelocityCommandScaling.PHYSICAL)
    assert result.rms_error_nm > 2.0


def test_bad_experiment_arguments_refused() -> None:
    with pytest.raises(ConfigurationError, match="repeats"):
        chirp_bandwidth(3, repeats=0)
    with pytest.raises(ConfigurationError, match="cycles"):
        sine_tracking(3, leg_held=True, cycles=0)


def test_sine_generator_is_the_one_the_console_uses() -> None:
    sine = SineTorque(6.0, 0.1)
    assert sine.value(2.5) == pytest.approx(6.0 * math.sin(2 * math.pi * 0.1 * 2.5))
