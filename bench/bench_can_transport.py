"""CPU per CAN frame of the simulator's transport: python-can-remote against python-can's udp_multicast.

The far end is a process of its own that answers every frame with one frame, as the simulated drive
answers a SYNC with a TPDO, on the transport under test:

- remote: what `genu sim` runs, python-can-remote's RemoteServer on loopback bridging each client
  to a python-can `virtual` channel, and the drive's own `virtual` bus on that channel read by a
  python-can Notifier (the thread canopen's callbacks run in);
- udp_multicast: python-can's udp_multicast bus on both ends (real CAN frames, msgpack-packed, one
  datagram each), the far end's bus read by a Notifier.

This process sends `frames` frames paced at `rate_hz` and waits for each answer; the far end's CPU
time (user plus system, /proc) per frame is the figure, with the round trip's p50 and p99 beside.
udp_multicast needs multicast on loopback, which a normal host does not route (and Genu sends
nothing beyond loopback): the benchmark runs itself in a new user and network namespace
(`unshare -rn`, only its loopback, multicast routed to it). Run: `python -m bench.bench_can_transport`.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import uuid
from typing import Any

import can

from bench.bench_sim_cpu import process_cpu_s
from controller.processes import free_ports

Figure = dict[str, Any]
#: An IPv4 group of the administratively scoped range, routed to the namespace's loopback only.
GROUP = "239.255.70.1"
ANSWER_ID = 0x181
READY = "far end ready"


def _far_end(transport: str, channel: str, port: int) -> None:
    """Answer every frame with a TPDO-like frame until stdin closes."""
    server = None
    if transport == "remote":
        import threading

        from can_remote.server import RemoteServer

        server = RemoteServer("127.0.0.1", port, interface="virtual", channel=channel)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        bus: can.BusABC = can.Bus(interface="virtual", channel=channel)
    else:
        bus = can.Bus(interface="udp_multicast", channel=GROUP, port=port)
    answer = can.Message(arbitration_id=ANSWER_ID, data=bytes(8), is_extended_id=False)

    def on_message(msg: can.Message) -> None:
        if msg.arbitration_id != ANSWER_ID:
            bus.send(answer)

    notifier = can.Notifier(bus, [on_message], timeout=0.1)
    print(READY, flush=True)
    sys.stdin.read()
    notifier.stop()
    bus.shutdown()
    if server is not None:
        server.shutdown()


def _measure(transport: str, frames: int, rate_hz: float) -> Figure:
    channel = f"genu-bench-transport-{uuid.uuid4().hex}"
    (port,) = free_ports(1)
    far = subprocess.Popen(
        [sys.executable, "-m", "bench.bench_can_transport", "--far-end", transport, channel, str(port)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert far.stdout is not None and far.stdout.readline().strip() == READY
        if transport == "remote":
            bus: can.BusABC = can.Bus(interface="remote", channel=f"ws://127.0.0.1:{port}/")
        else:
            bus = can.Bus(interface="udp_multicast", channel=GROUP, port=port)
        try:
            sync = can.Message(arbitration_id=0x80, data=b"", is_extended_id=False)
            for _ in range(50):  # warm up
                bus.send(sync)
                bus.recv(1.0)
            round_trips: list[float] = []
            lost = 0
            cpu0 = process_cpu_s(far.pid)
            next_s = time.monotonic()
            for _ in range(frames):
                t0 = time.perf_counter()
                bus.send(sync)
                msg = bus.recv(0.1)
                while msg is not None and msg.arbitration_id != ANSWER_ID:
                    msg = bus.recv(0.1)
                if msg is None:
                    lost += 1
                else:
                    round_trips.append(time.perf_counter() - t0)
                next_s += 1.0 / rate_hz
                time.sleep(max(0.0, next_s - time.monotonic()))
            cpu_s = process_cpu_s(far.pid) - cpu0
        finally:
            bus.shutdown()
    finally:
        if far.stdin is not None:
            far.stdin.close()
        far.wait(timeout=10)
    round_trips.sort()
    n = len(round_trips)
    return {
        "transport": transport,
        "far_end_cpu_us_per_frame": cpu_s / frames * 1e6,
        "round_trip_p50_us": round_trips[n // 2] * 1e6 if n else float("nan"),
        "round_trip_p99_us": round_trips[min(n - 1, int(n * 0.99))] * 1e6 if n else float("nan"),
        "lost": lost,
    }


def run(frames: int = 3000, rate_hz: float = 1000.0) -> list[Figure]:
    """Both transports, in this (namespaced) process; see `main` for the namespace."""
    results = {t: _measure(t, frames, rate_hz) for t in ("remote", "udp_multicast")}
    remote = results["remote"]
    condition = (
        f"{frames} frames paced at {rate_hz:g} Hz, each answered by one frame from a process of its own; "
        f"user and network namespace, loopback only; load avg {os.getloadavg()[0]:.1f}"
    )
    figures: list[Figure] = []
    for transport, r in results.items():
        for key, unit in (("far_end_cpu_us_per_frame", "us"), ("round_trip_p50_us", "us"),
                          ("round_trip_p99_us", "us")):  # fmt: skip
            figures.append({
                "bench": "can_transport", "figure": f"{transport}: {key.replace('_', ' ')}",
                "value": r[key], "unit": unit, "condition": f"{condition}; {r['lost']} answers lost",
                "anchor": "python-can-remote (genu sim's transport)", "anchor_value": remote[key],
            })  # fmt: skip
    return figures


def _in_namespace() -> bool:
    return os.environ.get("GENU_BENCH_NETNS") == "1"


def main(argv: list[str]) -> int:
    if argv[:1] == ["--far-end"]:
        _far_end(argv[1], argv[2], int(argv[3]))
        return 0
    if not _in_namespace():
        unshare = shutil.which("unshare")
        if unshare is None:
            raise SystemExit("bench_can_transport: needs unshare (util-linux) for its network namespace")
        setup = (
            "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && "
            f"exec {sys.executable} -m bench.bench_can_transport {' '.join(argv)}"
        )
        env = {**os.environ, "GENU_BENCH_NETNS": "1"}
        return subprocess.run([unshare, "-rn", "sh", "-c", setup], env=env, check=False).returncode
    from bench.cli import format_table

    frames = int(argv[0]) if argv else 3000
    print(format_table(run(frames)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
