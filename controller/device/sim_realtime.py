"""The simulated drive against a clock: `advance` by a step, `run_realtime` against the wall clock.

Who receives the node's frames (`FrameDelivery`): canopen's notifier thread (tests that step
`advance`), the drive thread itself, or the sending thread when the bus hands frames over
(direct_bus.py, `genu sim`: no thread woken per frame). Whoever receives, the drive meets a frame
at its arrival: the physics and the timers first come to the present.
"""

from __future__ import annotations

import logging
import math
import threading
from enum import StrEnum
from typing import Any

import can

from controller.device.direct_bus import DirectBus
from controller.device.sim_canopen import SimCanopenNode
from controller.errors import ConfigurationError, DeviceError

logger = logging.getLogger(__name__)

#: How often `run_realtime` advances between SYNCs while canopen's notifier thread receives the
#: frames (a timer that a frame sets is seen at this thread's next wake-up), s.
REALTIME_PERIOD_S = 0.002
#: While the drive thread or the sender receives the frames: the longest `run_realtime` goes
#: without advancing, s. Timers (heartbeat produced or missed, a delayed frame) wake it at their own
#: instants, and a SYNC, an SDO request or a status read advances first; only what the drive detects
#: by itself between SYNCs (an over-current's window, the end of a stop ramp) goes out this much
#: later at most.
IDLE_ADVANCE_S = 0.01
#: The longest `run_realtime` waits before it looks at `stop` again, s.
_STOP_POLL_S = 0.1


class FrameDelivery(StrEnum):
    """Which thread hands the node's received frames to canopen."""

    NOTIFIER = "notifier"  # canopen's notifier thread
    DRIVE_THREAD = "drive_thread"  # run_realtime, between its advances
    SENDER_THREAD = "sender_thread"  # the sending bus's thread (a DirectBus only)


class SimRealtimeNode(SimCanopenNode):
    """Stepping and real time for SimulatedEpos (its base class)."""

    _physics_dt_s: float
    _step_end_s: float | None

    def _init_realtime(self) -> None:
        self._delivery = FrameDelivery.NOTIFIER
        self._listeners: list[Any] = []
        self._drive_wake_s = 0.0  # when the drive thread next wakes by itself (SENDER_THREAD)
        self._wake = threading.Event()  # a frame set a timer earlier than that
        self._receive_failure: Exception | None = None
        self._realtime_ended = False  # run_realtime returned: a frame from the sender is dropped

    def _connect(self, delivery: FrameDelivery) -> None:
        """Route the node's received frames as `delivery` says (SimulatedEpos.start)."""
        network = self.network
        bus = network.bus
        if delivery is FrameDelivery.SENDER_THREAD and not isinstance(bus, DirectBus):
            raise ConfigurationError(
                f"delivery={delivery.value}: needs a genu_direct bus, not {type(bus).__name__}"
            )
        self._delivery = delivery
        if bus is None:
            return
        if delivery is FrameDelivery.NOTIFIER:
            if network.notifier is None:
                network.connect()
            return
        self._listeners = list(network.listeners)  # canopen's MessageListener

    def _start_receiving(self) -> None:
        """With SENDER_THREAD, the bus hands frames over from now on (SimulatedEpos.start, once booted)."""
        bus = self.network.bus
        if isinstance(bus, DirectBus) and self._delivery is FrameDelivery.SENDER_THREAD:
            bus.set_receiver(self._on_frame)

    def advance(self, dt_s: float) -> None:
        """Step physics and drive by dt_s (in physics sub-steps), then the clock-driven timers."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"dt_s={dt_s} must be finite and >= 0")
        with self._lock:
            end_s = self._clock()
            remaining = dt_s
            try:
                while remaining > 1e-12:
                    step = min(self._physics_dt_s, remaining)
                    remaining -= step
                    self._step_end_s = end_s - remaining  # the instant this step simulates
                    self._step_drive(step)
            finally:
                self._step_end_s = None
            self._timers()
            if self._event_tpdos or self._pdo_dirty:  # SYNC-only mappings skip this
                self._send_event_tpdos()
        self.network.release_due()

    def run_realtime(self, stop: threading.Event) -> None:
        """Advance against the injected clock (wall time in the simulator process) until `stop` is
        set: at each frame received, at each timer's instant and otherwise after REALTIME_PERIOD_S
        (IDLE_ADVANCE_S unless canopen's notifier receives the frames) without an advance.

        With FrameDelivery.DRIVE_THREAD this thread also receives the node's frames, waiting for the
        next one only until the next advance is due; with SENDER_THREAD the sender hands them over
        and wakes this thread only when a frame brought a timer forward. The physics still steps at
        the drive rate inside `advance`; only the thread wakes less often (each wake-up cost more
        CPU than a step)."""
        delivery = self._delivery
        bus = self.network.bus if delivery is FrameDelivery.DRIVE_THREAD else None
        idle_s = REALTIME_PERIOD_S if delivery is FrameDelivery.NOTIFIER else IDLE_ADVANCE_S
        with self._lock:
            self._realtime_last_s = self._clock()
        try:
            while not stop.is_set():
                failure = self._receive_failure
                if failure is not None:
                    raise DeviceError("a frame received in the sender's thread failed") from failure
                self._wake.clear()
                with self._lock:  # a frame handled after this sees the wake-up and brings it forward
                    wake_s = self._next_advance_s(idle_s)
                    self._drive_wake_s = wake_s
                wait_s = min(wake_s - self._clock(), _STOP_POLL_S)
                if wait_s > 0.0:
                    if bus is not None:
                        msg = bus.recv(wait_s)
                        if msg is not None:
                            self._deliver(msg)
                    elif delivery is FrameDelivery.SENDER_THREAD:
                        self._wake.wait(wait_s)
                    else:
                        stop.wait(wait_s)
                    continue
                self._advance_realtime()
        except Exception:
            # This thread is the drive's clock (and with DRIVE_THREAD its only receiver): without it
            # the node is frozen, or deaf and mute.
            logger.exception("the simulated drive's thread failed; the node no longer answers")
            raise
        finally:
            with self._lock:
                self._realtime_last_s = None
                self._realtime_ended = True

    def _deliver(self, msg: can.Message) -> None:
        # The drive acts on a frame at its arrival: the physics and the timers first come to the
        # present (a heartbeat after the consumer's time still trips it; a quick stop starts its
        # ramp now, not at the last advance).
        with self._lock:
            self._advance_realtime()
            for listener in self._listeners:
                listener.on_message_received(msg)

    def _on_frame(self, msg: can.Message) -> None:
        """A frame from the channel, in the sending thread (FrameDelivery.SENDER_THREAD); once
        `run_realtime` has ended the node hears nothing, as when its drive thread received them."""
        if self._receive_failure is not None or self._realtime_ended:
            return  # the node is stopping: genu sim ends with the drive thread
        try:
            with self._lock:
                self._deliver(msg)
                if self._next_advance_s(IDLE_ADVANCE_S) < self._drive_wake_s:
                    self._wake.set()
        except Exception as exc:
            # Not raised into the sender (python-can-remote would close that client's connection
            # and the node would go on for the others): the drive thread raises it and stops.
            # canopen's listener logs and swallows its callbacks' exceptions; what gets here failed
            # in the drive's own advance (physics, timers) or on the bus.
            logger.exception("a frame received in the sender's thread failed; the drive stops")
            self._receive_failure = exc
            self._wake.set()

    def _advance_realtime(self) -> None:
        """Advance to the clock's present (the time since the last advance, in drive steps)."""
        with self._lock:
            last = self._realtime_last_s
            if last is None:
                return
            now = self._clock()
            if now > last:
                self._realtime_last_s = now
                self.advance(now - last)
