"""A python-can interface for one process's software CAN channel, where one bus may take its frames
in the sender's thread.

`genu sim` bridges the controller's frames (python-can-remote's server, one bus per client) to the
simulated drive on a channel inside its own process. On python-can's `virtual` interface every frame
crosses a queue and wakes the receiving thread, and that wake-up cost the simulator more than the
drive's handling of the frame (docs/bench-sim.md). Here the one bus of a channel given a `receiver`
(the drive's) has each frame from the channel's other buses handed to it in the sending thread, as
a CAN controller's interrupt hands a frame to its firmware; the other buses queue their frames for
`recv`, as on `virtual`. A frame reaches every queue before the receiver sees it, so an observer
(a bus log) reads a request before the answer the receiver sent to it, as on a wire.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import can

from controller.errors import ConfigurationError

#: The interface's name for `can.Bus(interface=...)` (the `can.interface` entry point, pyproject.toml).
INTERFACE = "genu_direct"

Receiver = Callable[[can.Message], None]

_channels: dict[str, list[DirectBus]] = {}
_channels_lock = threading.Lock()


class DirectBus(can.BusABC):
    """A bus on a process-local channel; frames sent reach every other open bus on the channel."""

    def __init__(
        self,
        channel: str,
        receiver: Receiver | None = None,
        receive_own_messages: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__(channel=channel, receive_own_messages=receive_own_messages, **kwargs)
        self.channel_info = f"genu direct channel {channel}"
        self._channel_id = channel
        self._receive_own = receive_own_messages
        self._receiver: Receiver | None = None
        self._queue: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self._open = True
        with _channels_lock:
            self._peers = _channels.setdefault(channel, [])
            self._peers.append(self)
        if receiver is not None:
            self.set_receiver(receiver)

    def set_receiver(self, receiver: Receiver | None) -> None:
        """Hand every later frame to `receiver` in the sender's thread (None: queue them for recv).

        One receiver per channel: a receiver answering in the sender's thread would otherwise run
        another receiver's handler inside its own (and a second drive's lock taken in the opposite
        order would deadlock the two)."""
        if receiver is not None:
            with _channels_lock:
                taken = [p for p in self._peers if p is not self and p._receiver is not None]
            if taken:
                raise ConfigurationError(f"channel={self._channel_id!r}: already has a receiver")
        self._receiver = receiver

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        # One copy for the queues (a frame received is only read) and one for the receiver, whose
        # canopen PDO maps keep the received data by reference; the sender may reuse its message.
        frame = self._copy(msg, time.time())
        receiving: list[tuple[Receiver, DirectBus]] = []
        for peer in tuple(self._peers):  # a copy: a peer may close while the frame goes round
            if (peer is self and not self._receive_own) or not peer._open:
                continue
            receiver = peer._receiver
            if receiver is None:
                peer._queue.put(frame)
            elif peer._matches_filters(frame):
                receiving.append((receiver, peer))
        # The queues first: what the receiver sends in answer is queued after this frame.
        for receiver, _ in receiving:
            receiver(self._copy(frame, frame.timestamp))

    def _copy(self, msg: can.Message, timestamp: float) -> can.Message:
        return can.Message(
            timestamp=timestamp,
            arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame,
            is_error_frame=msg.is_error_frame,
            channel=self._channel_id,
            dlc=msg.dlc,
            data=bytes(msg.data),
            is_fd=msg.is_fd,
            is_rx=True,
            bitrate_switch=msg.bitrate_switch,
            error_state_indicator=msg.error_state_indicator,
            check=False,
        )

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        try:
            return self._queue.get(timeout=timeout), False
        except queue.Empty:
            return None, False

    def shutdown(self) -> None:
        super().shutdown()
        if self._open:
            self._open = False
            self._receiver = None
            with _channels_lock:
                self._peers.remove(self)
                if not self._peers:
                    _channels.pop(self._channel_id, None)
