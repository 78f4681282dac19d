"""The live socket's telemetry path: pushed from the telemetry hub as samples arrive, coalesced, never
queued; each message names when its newest sample reached the backend and when it was sent."""

from __future__ import annotations

import asyncio
import math
import threading
import time

from backend.context import Role
from backend.live import Wakeup, decimate, newest_span
from backend.telemetry_hub import TelemetryHub


def test_the_hub_wakes_its_readers_and_hands_each_only_what_is_new(env) -> None:
    hub: TelemetryHub = env.svc.hub
    woken: list[int] = []
    stop_waking = hub.on_fresh(lambda: woken.append(1))
    first = env.controller.produce(10)
    hub.pump_once()
    assert woken == [1]
    hub.pump_once()  # nothing arrived: nobody is woken
    assert woken == [1]
    samples, arrivals, position = hub.since(None)
    assert samples == first and len(arrivals) == 10
    env.controller.produce(5)
    hub.pump_once()
    samples, arrivals, position = hub.since(position)
    assert [s.seq for s in samples] == [10, 11, 12, 13, 14]
    assert all(math.isfinite(t) for t in arrivals)
    assert hub.since(position)[0] == []
    # a restarted controller numbers from 0 again: the reader still gets its samples
    env.controller.next_seq = 0
    env.controller.produce(3)
    hub.pump_once()
    assert [s.seq for s in hub.since(position)[0]] == [0, 1, 2]
    stop_waking()
    env.controller.produce(1)
    hub.pump_once()
    assert woken == [1, 1, 1]


def test_a_reader_far_behind_gets_what_the_ring_still_holds(env) -> None:
    hub: TelemetryHub = env.svc.hub
    _, _, position = hub.since(None)
    env.controller.produce(2500)
    hub.pump_once()
    samples, _, _ = hub.since(position)
    assert len(samples) == 2000 and samples[-1].seq == 2499


def test_wakes_before_the_task_looks_count_as_one() -> None:
    async def scenario() -> tuple[bool, bool]:
        wake = Wakeup(asyncio.get_running_loop())
        callers = [threading.Thread(target=lambda: [wake() for _ in range(200)]) for _ in range(4)]
        for t in callers:
            t.start()
        for t in callers:
            t.join()
        await asyncio.sleep(0.01)
        woken = wake.event.is_set()
        wake.event.clear()
        await asyncio.sleep(0.05)  # no stale wake-up may arrive after the task looked
        return woken, wake.event.is_set()

    assert asyncio.run(scenario()) == (True, False)


def test_small_batches_are_thinned_to_the_same_samples_as_a_whole_second(env) -> None:
    samples = env.controller.produce(200)  # 1 s at 200 Hz
    whole = decimate(samples)
    pieces = [s for i in range(0, 200, 2) for s in decimate(samples[i : i + 2])]
    assert pieces == whole and 90 <= len(whole) <= 110
    assert newest_span(samples, 0.5) == 100  # the newest half second starts at index 100
    assert newest_span(samples[:10], 0.5) == 0


def test_telemetry_messages_carry_the_backend_times(env) -> None:
    client = env.client(Role.CLINICIAN)
    env.controller.produce(20)
    env.svc.hub.pump_once()
    with client.websocket_connect("/api/live") as ws:
        before = time.time()
        env.controller.produce(10)
        env.svc.hub.pump_once()
        message = None
        for _ in range(20):
            m = ws.receive_json()
            if m["type"] == "telemetry" and m["samples"][-1]["seq"] == 28:
                message = m
                break
        after = time.time()
    assert message is not None, "the new samples were not pushed"
    assert [s["seq"] for s in message["samples"]] == [20, 22, 24, 26, 28]
    assert before <= message["received_unix_s"] <= message["sent_unix_s"] <= after
