"""Spring calibration against the reference torque sensor, then START_TEST, on the running
controller against the simulated EPOS in another process, over CAN: the torque bandwidth with the
knee held, and the damping, stiffness and motor impedance tests with the knee driven by the
simulated patient along the motion the procedure asks for (SimControlClient.impose_motion).

The simulated EPOS exposes the ground-truth spring torque as the bench's torque sensor, a CiA 404
node on the same bus (controller/device/torque_sensor.py). Each procedure runs in a worker thread
of `genu controller` while its loop keeps ticking; this test plays the backend: it provides the knee
fixture asked for by setting the simulated patient, confirms, watches the progress in STATUS and
fetches the result.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from controller.contract.motion import motion_from_wire
from controller.control.sensing import SpringCalibration
from controller.identify.calibration_store import save_calibration
from controller.identify.controller_dut import fixture_behaviour
from controller.identify.dut import HeldKnee
from controller.identify.frequency_response import (
    ImpedanceTest,
    ImposedChirpSpec,
    impedance_bandwidth,
    torque_bandwidth,
)
from controller.identify.lockstep_dut import LockstepDut, LockstepOptions
from controller.identify.motor_impedance import motor_impedance_test
from controller.identify.signals import ChirpSpec
from controller.link.messages import CommandKind
from controller.modes import PatientBehaviour
from controller.plant.parameters import default_parameters
from tests.integration.orthosis import Orthosis, running_orthosis
from tests.integration.test_calibration_on_controller import play_backend_until_done

SENSOR_ENV = {"GENU_TORQUE_SENSOR_NODE_ID": "2", "GENU_SIM_TORQUE_SENSOR_NODE_ID": "2"}
OUTPUT_COUNT_RAD = 2 * math.pi / 2000

pytestmark = pytest.mark.integration

#: A shorter sweep than the paper's 4 x 20 s, so that the test takes seconds of wall time.
CHIRP = {"test": "torque_bandwidth", "amplitude_nm": 3.0, "stop_hz": 20.0, "sweep_s": 6.0, "repetitions": 2}


def characterization_status(o: Orthosis) -> dict[str, Any]:
    status: dict[str, Any] = o.ok(CommandKind.STATUS).data["characterization"]
    return status


def play_backend(o: Orthosis, timeout_s: float) -> tuple[dict[str, Any], list[float]]:
    """Hold the knee or impose the motion asked for, confirm, and record the progress seen until
    the test ends (as backend/characterization.py does)."""
    end = time.monotonic() + timeout_s
    seen: list[float] = []
    while time.monotonic() < end:
        status = characterization_status(o)
        if status["state"] != "running":
            return status, seen
        seen.append(float(status["progress"]))
        if status["fixture"] == "held":
            o.sim.set_behaviour(fixture_behaviour(HeldKnee()))
            o.ok(CommandKind.START_TEST, {"confirm": True})
        elif status["fixture"] == "imposed_motion":
            o.sim.impose_motion(motion_from_wire(status["fixture_motion"]))
            o.ok(CommandKind.START_TEST, {"confirm": True})
        time.sleep(0.2)
    raise AssertionError(f"test did not finish within {timeout_s} s: {characterization_status(o)}")


def wait_until_ready(o: Orthosis, timeout_s: float = 5.0) -> None:
    """The worker disables the drive at the end of a test: stopping, then ready, without a fault."""
    end = time.monotonic() + timeout_s
    while (status := o.ok(CommandKind.STATUS).data)["safety_state"] != "ready":
        assert time.monotonic() < end and not status["fault"], status
        time.sleep(0.1)
    assert not status["fault"], status


def lockstep_bandwidth_hz() -> float:
    spec = ChirpSpec(amplitude=3.0, stop_hz=20.0, sweep_s=6.0, repetitions=2)
    return torque_bandwidth(LockstepDut(LockstepOptions(spring_number=3)), spec).bandwidth.bandwidth_hz


def test_spring_calibration_then_torque_bandwidth_on_the_running_controller(tmp_path: Path) -> None:
    calibration_dir = tmp_path / "calibration"  # nothing stored: the controller starts uncalibrated
    with running_orthosis(
        tmp_path, calibration_dir, behaviour=PatientBehaviour.HELD, extra_env=SENSOR_ENV
    ) as o:
        o.start_console_heartbeat()
        o.ok(CommandKind.HEARTBEAT)  # the console is there before a procedure enables the drive
        refused = o.command(CommandKind.START_TEST, CHIRP)
        assert not refused.ok and "calibrate" in refused.reason

        # Spring calibration against the sensor: 0.14 deg steps, a short dwell (the paper's is 10 s).
        o.ok(CommandKind.CALIBRATE, {"procedure": "spring", "dwell_s": 0.15})
        final = play_backend_until_done(o, 90.0)
        assert final["state"] == "succeeded", final
        print(f"spring on the running controller: {final['message']}")
        stored = json.loads((calibration_dir / "spring-3.json").read_text())
        truth = default_parameters(3).spring
        for direction in ("extension", "compression"):
            key = f"stiffness_{direction}_nm_per_rad"
            assert stored[key] == pytest.approx(getattr(truth, key), rel=0.03), (direction, stored[key])
        assert abs(stored["backlash_rad"] - truth.backlash_rad) <= OUTPUT_COUNT_RAD, stored["backlash_rad"]
        assert o.ok(CommandKind.STATUS).data["calibrated"] is True

        assert characterization_status(o)["state"] == "idle"
        missing = o.command(CommandKind.START_TEST, {"result": "torque_bandwidth"})
        assert not missing.ok and missing.reason.startswith("result=")
        bad = o.command(CommandKind.START_TEST, {**CHIRP, "amplitude_nm": float("nan")})
        assert not bad.ok and "amplitude_nm" in bad.reason

        started = o.ok(CommandKind.START_TEST, CHIRP)
        assert started.data["characterization"]["state"] == "running"
        again = o.command(CommandKind.START_TEST, CHIRP)
        assert not again.ok
        busy = o.command(CommandKind.CALIBRATE, {"procedure": "backlash"})
        assert not busy.ok

        final, progress = play_backend(o, 60.0)
        assert final["state"] == "succeeded", final
        assert any(0.1 < p < 0.95 for p in progress), progress  # reported while it ran
        result = o.ok(CommandKind.START_TEST, {"result": "torque_bandwidth"}).data["result"]
        print(f"torque bandwidth on the running controller: {final['message']}")
        assert result["torque_controller"] == "hinf" and result["spring"] == 3
        assert Path(result["stored_in"]).is_file()
        assert len(result["frequency_hz"]) == len(result["magnitude_db"]) == len(result["coherence"])
        # The same chain and physics on the lockstep path. Over CAN the bandwidth comes out lower
        # (8.2 against 9.3 Hz when measured): TPDOs that miss their SYNC across processes add delay.
        twin = lockstep_bandwidth_hz()
        print(f"lockstep twin: {twin:.2f} Hz")
        assert result["bandwidth_hz"] == pytest.approx(twin, rel=0.2), (result["bandwidth_hz"], twin)
        assert result["coherence_ok"], result["warnings"]

        wait_until_ready(o)

        # An emergency stop aborts a running test; the earlier result stays the newest.
        o.ok(CommandKind.START_TEST, CHIRP)
        end = time.monotonic() + 10.0
        while characterization_status(o)["fixture"] != "held":
            assert time.monotonic() < end, characterization_status(o)
            time.sleep(0.05)
        o.ok(CommandKind.START_TEST, {"confirm": True})
        time.sleep(2.5)  # into the chirp
        o.ok(CommandKind.ESTOP, {"reason": "test stop during a torque FRF"})
        end = time.monotonic() + 5.0
        while (aborted := characterization_status(o))["state"] == "running":
            assert time.monotonic() < end, aborted
            time.sleep(0.05)
        assert aborted["state"] == "failed" and "fault" in aborted["message"], aborted
        newest = o.ok(CommandKind.START_TEST, {"result": "torque_bandwidth"}).data["result"]
        assert newest["stored_in"] == result["stored_in"]


# -- the imposed-motion tests ---------------------------------------------------------------------
#
# Each is checked against its lockstep twin: the same procedure, chain and physics with the same
# protocol, in one process without a bus. Over CAN a TPDO that misses its SYNC adds a tick (5 ms)
# of delay now and then, which only lowers a bandwidth: it moved the torque bandwidth (9.3 Hz) by
# 12 % and the damping bandwidth (7.4 Hz, where the law acts on a differentiated angle and 5 ms
# is 13 degrees of phase) by 18 % when measured, so the bound is 0.7 to 1.05 times the twin's.
# The stiffness bandwidth (1.3 Hz) hardly moves (within 10 % when measured: bound 20 %). The
# low-frequency gains are the rendered impedance, which a delay does not change: within 10 %,
# and |T_k| within 10 % of the k_v asked for (CEP 2015 sec. 4.4.2: |T_k| -> k_v as f -> 0).

#: Short protocols (the defaults are 2 x 40 s sweeps): stiffness bandwidth about 1.3 Hz, so a
#: 0 -> 4 -> 0 Hz sweep; damping about 7 Hz at b_v = 5, a 0 -> 8 -> 0 Hz one, 0.02 rad so that the
#: torque (|T_b| about 9 N m s/rad times up to 1 rad/s) stays clear of the 12 N m trip level.
STIFFNESS = {"test": "stiffness", "gain": 30.0, "stop_hz": 4.0, "sweep_s": 10.0, "repetitions": 2}
DAMPING = {
    "test": "damping", "gain": 5.0, "amplitude_rad": 0.02, "stop_hz": 8.0, "sweep_s": 8.0, "repetitions": 2,
}  # fmt: skip


def lockstep_impedance(test: ImpedanceTest, args: dict[str, Any]) -> tuple[float, float]:
    """Bandwidth and low-frequency |T| of the twin with the protocol of `args`."""
    chirp = ChirpSpec(
        amplitude=1.0, stop_hz=args["stop_hz"], sweep_s=args["sweep_s"], repetitions=args["repetitions"]
    )
    dut = LockstepDut(LockstepOptions(spring_number=3))
    spec = ImposedChirpSpec(
        amplitude_rad=args.get("amplitude_rad", ImposedChirpSpec().amplitude_rad), chirp=chirp
    )
    bw = impedance_bandwidth(dut, test, args["gain"], spec).bandwidth
    return bw.bandwidth_hz, bw.reference_gain


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Orthosis]:
    """One orthosis for the three tests, its spring calibration stored beforehand (the procedure
    itself is tested above): CEP 2015 Table 2, which is the simulated spring."""
    tmp = tmp_path_factory.mktemp("imposed")
    calibration_dir = tmp / "calibration"
    save_calibration(SpringCalibration.published(3), calibration_dir, 3, source="CEP 2015 Table 2")
    with running_orthosis(tmp, calibration_dir, behaviour=PatientBehaviour.HELD, extra_env=SENSOR_ENV) as o:
        o.start_console_heartbeat()
        o.ok(CommandKind.HEARTBEAT)
        assert o.ok(CommandKind.STATUS).data["calibrated"] is True
        yield o


def run_test(o: Orthosis, args: dict[str, Any]) -> dict[str, Any]:
    # The three share one orthosis: a fault latched by the one before (e.g. a heartbeat trip on a
    # loaded machine) is reset first, as the engineer would, so that each test judges its own run.
    status = o.ok(CommandKind.STATUS).data
    if status["fault"] or status["drive_state"] == "fault":
        o.ok(CommandKind.RESET_FAULT)
        wait_until_ready(o)
    o.ok(CommandKind.START_TEST, args)
    final, progress = play_backend(o, 50.0)
    assert final["state"] == "succeeded", final
    assert any(0.1 < p < 0.95 for p in progress), progress
    print(f"{args['test']} on the running controller: {final['message']}")
    result: dict[str, Any] = o.ok(CommandKind.START_TEST, {"result": args["test"]}).data["result"]
    assert Path(result["stored_in"]).is_file()
    wait_until_ready(o)
    return result


def test_stiffness_control_against_an_imposed_oscillation(calibrated: Orthosis) -> None:
    result = run_test(calibrated, STIFFNESS)
    twin_bw, twin_gain = lockstep_impedance(ImpedanceTest.STIFFNESS, STIFFNESS)
    print(f"|T_k| {result['reference_gain']:.2f}; lockstep twin: {twin_bw:.2f} Hz, |T_k| {twin_gain:.2f}")
    assert result["gain"] == STIFFNESS["gain"]
    assert result["reference_gain"] == pytest.approx(STIFFNESS["gain"], rel=0.1)
    assert result["reference_gain"] == pytest.approx(twin_gain, rel=0.1)
    assert result["bandwidth_hz"] == pytest.approx(twin_bw, rel=0.2), (result["bandwidth_hz"], twin_bw)
    assert result["coherence_ok"], result["warnings"]


def test_damping_control_against_an_imposed_oscillation(calibrated: Orthosis) -> None:
    result = run_test(calibrated, DAMPING)
    twin_bw, twin_gain = lockstep_impedance(ImpedanceTest.DAMPING, DAMPING)
    print(f"|T_b| {result['reference_gain']:.2f}; lockstep twin: {twin_bw:.2f} Hz, |T_b| {twin_gain:.2f}")
    # The device's own damping adds to b_v (CEP 2015 Fig. 16: about 3 N m s/rad).
    assert result["reference_gain"] > DAMPING["gain"]
    assert result["reference_gain"] == pytest.approx(twin_gain, rel=0.1)
    assert 0.7 * twin_bw <= result["bandwidth_hz"] <= 1.05 * twin_bw, (result["bandwidth_hz"], twin_bw)


def test_motor_impedance_against_imposed_velocities(calibrated: Orthosis) -> None:
    result = run_test(calibrated, {"test": "motor_impedance"})
    twin = motor_impedance_test(LockstepDut(LockstepOptions(spring_number=3))).fit
    print(
        f"lockstep twin: a1 {twin.bias_nm:.3g}, a2 {twin.friction_nm:.3g}, a3 {twin.damping_nm_s_per_rad:.3g}"
    )
    # The simulator starts the strokes when it is told to, the procedure once confirmed: the
    # offset found from the knee angle is the time between the two (tens of ms over the link).
    assert abs(result["motion_offset_s"]) < 0.3, result["motion_offset_s"]
    # The H-infinity loop makes the device a damper (docs/characterization.md): a3 dominates.
    assert result["damping_nm_s_per_rad"] == pytest.approx(twin.damping_nm_s_per_rad, rel=0.15)
    for key in ("bias_nm", "friction_nm"):
        assert abs(result[key]) < 0.5, (key, result[key])
