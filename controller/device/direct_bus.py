"""A python-can interface for one process's software CAN channel, where a bus may take its frames in
the sender's thread.

`genu sim` bridges the controller's frames (python-can-remote's server, one bus per client) to the
simulated drive on a channel inside its own process. On python-can's `virtual` interface every frame
crosses a queue and wakes the receiving thread, and that wake-up cost the simulator more than the
drive's handling of the frame (docs/bench-sim.md). Here a bus given a `receiver` has each frame from
the channel's other buses handed to it in the sending thread, as a CAN controller's interrupt hands
a frame to its firmware; a bus without one queues its frames for `recv`, as `virtual` does. Framing,
broadcast to every other bus of the channel and the timestamps are `virtual`'s.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import can

#: The interface's name for `can.Bus(interface=...)` (the `can.interface` entry point, pyproject.toml).
INTERFACE = "genu_direct"

Receiver = Callable[[can.Message], None]

_channels: dict[str, list[DirectBus]] = {}
_channels_lock = threading.Lock()


class DirectBus(can.BusABC):
    """A bus on a process-local channel; frames sent reach every other open bus on the channel."""

    def __init__(self, channel: str, receiver: Receiver | None = None, **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"genu direct channel {channel}"
        self._channel_id = channel
        self._receiver = receiver
        self._queue: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self._open = True
        with _channels_lock:
            self._peers = _channels.setdefault(channel, [])
            self._peers.append(self)

    def set_receiver(self, receiver: Receiver | None) -> None:
        """Hand every later frame to `receiver` in the sender's thread (None: queue them for recv)."""
        self._receiver = receiver

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        # One copy for all the receivers: none of them changes a received frame (canopen copies the
        # data it keeps), and the sender may reuse its message at once.
        frame = can.Message(
            timestamp=time.time(),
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
        for peer in tuple(self._peers):  # a copy: a peer may close while the frame goes round
            if peer is self:
                continue
            receiver = peer._receiver
            if receiver is None:
                peer._queue.put(frame)
            else:
                receiver(frame)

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
            with _channels_lock:
                self._peers.remove(self)
                if not self._peers:
                    _channels.pop(self._channel_id, None)
