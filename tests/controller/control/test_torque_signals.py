import math

import numpy as np
import pytest

from controller.control.torque_signals import (
    ChirpTorque,
    SineTorque,
    StepTorque,
    signal_from_dict,
    signal_to_dict,
)
from controller.errors import CommandRejected


def test_sine_and_step() -> None:
    s = SineTorque(6.0, 0.1)
    assert s.value(2.5) == pytest.approx(6.0)
    assert StepTorque(2.0, 1.0).value(0.99) == 0.0
    assert StepTorque(2.0, 1.0).value(1.0) == 2.0


def test_chirp_sweeps_up_and_down_and_ends() -> None:
    c = ChirpTorque()  # CEP 2015 Fig. 14: 5 N m, 0 -> 20 -> 0 Hz in 20 s, 4 times
    assert c.frequency_hz(0.0) == 0.0
    assert c.frequency_hz(10.0) == pytest.approx(20.0)
    assert c.frequency_hz(15.0) == pytest.approx(10.0)
    assert c.frequency_hz(25.0) == pytest.approx(10.0)
    assert c.finished(80.0) and not c.finished(79.9)
    assert c.value(85.0) == 0.0
    # Instantaneous frequency from zero crossings around t = 5 s (10 Hz expected).
    t = np.arange(4.5, 5.5, 1e-4)
    v = np.array([c.value(float(x)) for x in t])
    crossings = np.count_nonzero(np.diff(np.sign(v)) != 0)
    assert crossings == pytest.approx(2 * 10.0, abs=1)
    assert np.max(np.abs(v)) <= 5.0 + 1e-12


def test_limits() -> None:
    with pytest.raises(CommandRejected, match="amplitude_nm"):
        SineTorque(20.0, 1.0)
    with pytest.raises(CommandRejected, match="frequency_hz"):
        SineTorque(1.0, math.nan)
    with pytest.raises(CommandRejected, match="repeats"):
        ChirpTorque(repeats=0)


def test_dict_round_trip_and_refusals() -> None:
    for sig in (SineTorque(6.0, 0.1), ChirpTorque(), StepTorque(-2.0, 1.0)):
        assert signal_from_dict(signal_to_dict(sig)) == sig
    with pytest.raises(CommandRejected, match="kind") as e:
        signal_from_dict({"kind": "square"})
    assert e.value.field == "signal.kind"
    with pytest.raises(CommandRejected) as e:
        signal_from_dict({"kind": "sine", "amplitude_nm": 30.0, "frequency_hz": 1.0})
    assert e.value.field == "signal.amplitude_nm"
    with pytest.raises(CommandRejected) as e:
        signal_from_dict({"kind": "sine", "amplitude_nm": "big", "frequency_hz": 1.0})
    assert e.value.field == "signal.amplitude_nm"
    with pytest.raises(CommandRejected) as e:
        signal_from_dict({"kind": "step", "amplitude_nm": 1.0, "colour": 3})
    assert e.value.field == "signal.colour"
    with pytest.raises(CommandRejected):
        signal_from_dict({"kind": "sine"})
