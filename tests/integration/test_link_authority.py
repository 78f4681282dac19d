"""One authority over the orthosis, across processes: `genu sim` and `genu controller` as their own
processes, a stranger's script as a third. Only Genu's keys command, stop or read the device, motion
commands need a session the backend opened, and the console's stop still goes through at once."""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import canopen
import pytest

from controller.device.drive_profile import drive_profile
from controller.link.keys import KEYS_DIR_ENV, load_keys
from controller.link.messages import CommandKind
from controller.modes import DriveKind
from tests.integration.orthosis import TEST_SESSION, calibrate, running_orthosis

TICK_S = 1.0 / 200.0
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def calibration_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return calibrate(tmp_path_factory.mktemp("calibration"))


def _attack(o: object, with_keys: bool) -> dict[str, object]:
    e = o.endpoints  # type: ignore[attr-defined]
    argv = [sys.executable, "-m", "tests.integration.attacker", e.command, e.telemetry, e.estop,
            o.env["GENU_SIM_CONTROL_ENDPOINT"]]  # type: ignore[attr-defined]  # fmt: skip
    if with_keys:  # the worst case: the controller's public key leaked; the stranger has its own pair
        argv.append(load_keys().server_public.decode())
    # The stranger's environment names no key directory of Genu's (it could not read it anyway).
    env = {k: v for k, v in os.environ.items() if k != KEYS_DIR_ENV}
    env[KEYS_DIR_ENV] = os.path.join(tempfile.mkdtemp(prefix="stranger-"), "keys")
    env["PYTHONPATH"] = str(ROOT)
    out = subprocess.run(argv, env=env, capture_output=True, timeout=30, check=True)
    result: dict[str, object] = json.loads(out.stdout)
    return result


@pytest.mark.parametrize("with_keys", [False, True], ids=["no keys", "own keys"])
def test_a_stranger_gets_no_command_and_no_stop_through_and_the_console_stop_still_works(
    tmp_path: Path, calibration_dir: Path, with_keys: bool
) -> None:
    with running_orthosis(tmp_path, calibration_dir) as o:
        o.start_console_heartbeat()
        before = o.ok(CommandKind.STATUS).data
        seen = _attack(o, with_keys)
        after = o.ok(CommandKind.STATUS).data
        sim = o.sim.status()
        samples = o.collect(0.3)
        # The console's stop, on Genu's own client: acknowledged by the estop thread, not the tick.
        times_ms = []
        for _ in range(10):
            t0 = time.perf_counter()
            assert o.link.estop("console stop", timeout_s=1.0).ok
            times_ms.append((time.perf_counter() - t0) * 1e3)
        stopped = o.ok(CommandKind.STATUS).data
    print(
        f"stranger ({'own keys' if with_keys else 'no keys'}): {len(seen['answers'])} answers, "  # type: ignore[arg-type]
        f"{seen['telemetry_messages']} telemetry messages; console estop acknowledged in p50 "
        f"{statistics.median(times_ms):.2f} ms, max {max(times_ms):.2f} ms (tick {TICK_S * 1e3:.0f} ms)"
    )
    assert seen == {"answers": [], "telemetry_messages": 0}
    assert not after["enabled"] and after["safety_state"] == before["safety_state"]
    assert after["torque_limit_nm"] == before["torque_limit_nm"] and after["mode"] == before["mode"]
    assert after["session"] == TEST_SESSION["session"] and not after["fault"]  # no stop got through
    assert sim["faults_injected"] == []
    assert all(abs(s.desired_torque_nm) < 1e-9 for s in samples)
    # The console's stop is compliant (docs/safety.md); from READY it latches with the power stage off.
    assert stopped["safety_state"] == "stopped_fault" and stopped["fault"] == "emergency_stop"


def _vendor_id(drive: DriveKind) -> int:
    od = canopen.objectdictionary.import_od(str(drive_profile(drive).eds_path()))
    return int(od[0x1018][1].default)


def test_set_limits_outside_a_session_is_refused_with_the_reason(
    tmp_path: Path, calibration_dir: Path, drive: DriveKind
) -> None:
    with running_orthosis(tmp_path, calibration_dir, drive=drive) as o:
        before = o.ok(CommandKind.STATUS).data
        o.ok(CommandKind.CLOSE_SESSION, {"session": TEST_SESSION["session"]})
        reply = o.command(CommandKind.SET_LIMITS, {"torque_limit_nm": 15.0, "knee_max_rad": 2.1})
        enable = o.command(CommandKind.ENABLE)
        after = o.ok(CommandKind.STATUS).data
    # The controller says what it drives, as the drive said on the bus at boot (0x1018, 0x1008).
    assert before["device_kind"] == "simulated"
    identity = before["drive_identity"]
    # 0x1018:01 as the simulated drive serves it: maxon's 0xFB on the EPOS, its EDS's on CiA 402.
    assert identity["vendor_id"] == _vendor_id(drive) and "simulated" in identity["device_name"]
    assert not reply.ok and reply.data["field"] == "session" and "no session is open" in reply.reason
    assert not enable.ok and enable.data["field"] == "session"
    assert after["torque_limit_nm"] == before["torque_limit_nm"] and not after["enabled"]


def test_a_stranger_puts_no_frame_on_the_simulated_bus(tmp_path: Path, calibration_dir: Path) -> None:
    """The simulator's python-can-remote server admits only sockets of its own user
    (controller/device/loopback_peer.py): a process of another user on the host gets no websocket,
    no web page, and Genu's own listener on the bus sees none of its frames."""
    if os.getuid() != 0:
        pytest.skip("playing another user needs root (the attacker drops to nobody)")
    with running_orthosis(tmp_path, calibration_dir) as o:
        channel = o.can_channel
        port = channel.rsplit(":", 1)[1].strip("/")
        listener = can.Bus(interface="remote", channel=channel)
        seen: list[can.Message] = []
        done = threading.Event()

        def listen() -> None:
            while not done.is_set():
                msg = listener.recv(0.05)
                if msg is not None and msg.arbitration_id in (0x000, 0x7E5):
                    seen.append(msg)

        thread = threading.Thread(target=listen, daemon=True)
        thread.start()
        out = subprocess.run(
            [sys.executable, "-m", "tests.integration.bus_attacker", port],
            env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT, capture_output=True, timeout=60,
            check=True,
        )  # fmt: skip
        attack = json.loads(out.stdout)
        time.sleep(0.3)
        # Genu's own client on the same bus gets through, so the listener did listen.
        own = can.Bus(interface="remote", channel=channel)
        own.send(can.Message(arbitration_id=0x7E5, data=b"GENU", is_extended_id=False))
        time.sleep(0.3)
        done.set()
        thread.join(timeout=2.0)
        own.shutdown()
        listener.shutdown()
        status = o.ok(CommandKind.STATUS).data
        sim = o.sim.status()
        log = (tmp_path / "sim.log").read_text()
    print(f"stranger (uid {attack['uid']}) on the bus: {attack['bus']}; web page: {attack['page']}")
    assert attack["uid"] == 65534
    assert not attack["bus"]["connected"] and attack["bus"]["sent"] == 0, attack
    assert attack["page"]["status"] is None, attack
    assert [bytes(m.data) for m in seen] == [b"GENU"], [(hex(m.arbitration_id), bytes(m.data)) for m in seen]
    # The NMT stop never reached the drive. (A drive_emcy latched on a loaded machine, the drive's
    # heartbeat consumer, is not the stranger's: it sent nothing.)
    assert sim["nmt_state"] == "OPERATIONAL", (sim, status["fault"])
    assert "CAN server: refused" in log
