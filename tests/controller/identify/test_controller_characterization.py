"""START_TEST's controller side: arguments re-validated, the worker driven by ticks from this
thread through a real ControlChain, aborted by a fault or a stop, results kept and stored."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import signal

from controller.control.chain import ControlChain
from controller.control.sensing import SpringCalibration, TorqueSensing
from controller.control.torque import make_torque_controller
from controller.device.drive_io import DriveFeedback
from controller.errors import CommandRejected
from controller.identify.controller_characterization import (
    CharacterizationTest,
    ControllerCharacterization,
    TestRequest,
    TestState,
    frf_payload,
    parse_request,
    store_result,
)
from controller.identify.frequency_response import FrfRun
from controller.identify.frf import measure_bandwidth
from controller.identify.signals import ChirpSpec
from controller.modes import TorqueControllerKind

RATE_HZ = 200.0


def parse(args: dict[str, Any]) -> TestRequest:
    return parse_request(args, torque_limit_nm=10.0, loop_rate_hz=RATE_HZ)


def test_defaults_are_the_papers_protocol_and_bad_values_name_their_field() -> None:
    request = parse({"test": "torque_bandwidth"})
    assert request.chirp == ChirpSpec()  # 5 N m, 0 -> 20 -> 0 Hz in 20 s, four times
    short = parse({"test": "torque_bandwidth", "amplitude_nm": 3, "sweep_s": 6, "repetitions": 2})
    assert short.chirp is not None and short.chirp.duration_s == 12.0 and short.chirp.amplitude == 3.0
    assert parse({"test": "damping", "gain": 10}).gain == 10.0
    for args, field in (
        ({"test": "sweep"}, "test"),
        ({"test": "torque_bandwidth", "amplitude_nm": 12.0}, "amplitude_nm"),  # above the torque limit
        ({"test": "torque_bandwidth", "amplitude_nm": math.nan}, "amplitude_nm"),
        ({"test": "torque_bandwidth", "stop_hz": 60.0}, "stop_hz"),  # above loop rate / 5
        ({"test": "torque_bandwidth", "repetitions": True}, "repetitions"),
        ({"test": "stiffness"}, "gain"),
        ({"test": "stiffness", "gain": math.inf}, "gain"),
    ):
        with pytest.raises(CommandRejected) as refused:
            parse(args)
        assert refused.value.field == field, (args, refused.value)


def test_payload_is_plain_json_and_is_stored(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    x = rng.standard_normal(8000)
    # A first-order low-pass at 5 Hz: the -3 dB point is 5 Hz.
    b, a = signal.butter(1, 5.0, fs=RATE_HZ)
    y = signal.lfilter(b, a, x)
    frf, bw = measure_bandwidth(x, y, RATE_HZ, max_hz=40.0)
    payload = frf_payload(FrfRun("torque", np.arange(x.size) / RATE_HZ, x, y, frf, bw))
    assert payload["bandwidth_hz"] == pytest.approx(5.0, rel=0.05)
    assert 0 < len(payload["frequency_hz"]) <= 200
    assert payload["frequency_hz"] == sorted(payload["frequency_hz"])
    text = json.dumps(payload, allow_nan=False)  # refuses NaN and infinity
    path = store_result(tmp_path, {"test": "torque_bandwidth", "finished_unix_s": 1.8e9, **payload})
    stored = json.loads(path.read_text())
    assert stored == json.loads(text) | {"test": "torque_bandwidth", "finished_unix_s": 1.8e9}


class Loop:
    """The runtime's tick, reduced: a real chain on an ideal velocity-sourced drive (the motor turns
    at the set-point of the previous tick, the knee is clamped), ticked from this thread."""

    def __init__(self, characterization: ControllerCharacterization) -> None:
        self.characterization = characterization
        dt = 1.0 / RATE_HZ
        self.chain = ControlChain(
            TorqueSensing(SpringCalibration.published(3), RATE_HZ),
            make_torque_controller(TorqueControllerKind.HINF, dt),
        )
        self.moving = False
        self.t_s = 0.0
        self.fault: str | None = None
        self.motor_counts = 0.0
        self.velocity_rad_per_s = 0.0

    def enable(self) -> None:
        self.moving = True

    def disable(self) -> None:
        self.moving = False

    def tick(self) -> bool:
        self.motor_counts += self.velocity_rad_per_s / (2 * math.pi) * 4096.0 / RATE_HZ
        rpm = round(self.chain.sensing.units.setpoint_rpm(self.velocity_rad_per_s))
        feedback = DriveFeedback(0x0637, round(self.motor_counts), rpm, 0, 0, self.t_s)
        if self.moving != self.chain.enabled:  # as the runtime follows the supervisor
            (self.chain.enable if self.moving else self.chain.disable)()
        override = self.characterization.before_tick(self.chain)
        out = self.chain.tick(self.chain.sensing.units.measurement(feedback), self.t_s)
        self.t_s += 1.0 / RATE_HZ
        velocity = out.motor_velocity_command_rad_per_s if override is None else override
        self.velocity_rad_per_s = velocity if self.moving else 0.0
        done = self.characterization.after_tick(out, feedback, velocity, self.fault, self.moving)
        time.sleep(0.0005)  # let the worker take this tick (the real loop ticks every 5 ms)
        return done

    def run(self, max_ticks: int, *, fault_at: int | None = None) -> int:
        for k in range(max_ticks):
            if self.characterization.status()["fixture"]:
                assert self.characterization.confirm_fixture()
            if fault_at is not None and k == fault_at:
                self.fault = "fault estop: pressed"
            if self.tick():
                return k
        raise AssertionError(f"not finished: {self.characterization.status()}")


def start(loop: Loop, tmp_path: Path) -> None:
    request = parse({"test": "torque_bandwidth", "amplitude_nm": 2.0, "sweep_s": 2.0, "repetitions": 2})
    loop.characterization.start(
        request,
        {"torque_controller": "hinf"},
        enable=loop.enable,
        disable=loop.disable,
        settle_s=0.1,
        store=lambda payload: store_result(tmp_path, payload),
    )


def test_a_test_runs_on_the_ticks_and_keeps_its_result(tmp_path: Path) -> None:
    characterization = ControllerCharacterization(RATE_HZ)
    loop = Loop(characterization)
    start(loop, tmp_path)
    assert characterization.active and characterization.status()["state"] == "running"
    with pytest.raises(CommandRejected):
        start(loop, tmp_path)  # one at a time
    loop.run(20000)
    status = characterization.status()
    assert status["state"] == TestState.SUCCEEDED.value and status["progress"] == 1.0, status
    assert status["results"] == ["torque_bandwidth"]
    result = characterization.result(CharacterizationTest.TORQUE_BANDWIDTH)
    assert result is not None and result["torque_controller"] == "hinf"
    assert result["bandwidth_hz"] is not None and 1.0 < result["bandwidth_hz"] < 40.0
    assert Path(result["stored_in"]).is_file()
    assert not characterization.active and not loop.moving


def test_a_fault_aborts_and_keeps_no_result(tmp_path: Path) -> None:
    characterization = ControllerCharacterization(RATE_HZ)
    loop = Loop(characterization)
    start(loop, tmp_path)
    loop.run(20000, fault_at=300)
    status = characterization.status()
    assert status["state"] == "failed" and "estop" in status["message"], status
    assert characterization.result(CharacterizationTest.TORQUE_BANDWIDTH) is None
    assert list(tmp_path.iterdir()) == []
