"""A log of every CAN frame on the drive's bus, in python-can's own formats (BLF or ASC).

The log listens on a bus of its own on the master's channel (a second socket on SocketCAN, a second
python-can-remote client, a second virtual bus), so it sees the master's frames and the drive's alike
and never touches the control loop's bus or thread: python-can's `Notifier` thread hands each frame
to python-can's writer. Nothing is ever sent on it. Files open with `can.LogReader` (and Vector's
tools for BLF) for incident review and replay.

BLF is written in compressed containers; the container is kept small (16 KiB) so that a killed
process loses only the open container and the file's buffer: about 1000 frames, a second of Genu's
traffic at 200 Hz (tests/controller/device/test_bus_log.py kills a writer). One file per controller
run; a session's frames are found by its start and end times.
"""

from __future__ import annotations

import logging
import time
from enum import StrEnum
from pathlib import Path
from typing import Any

import can

from controller.errors import ConfigurationError, DeviceError
from controller.settings import CanSettings

logger = logging.getLogger(__name__)

#: BLF container size: what a crash can lose.
BLF_CONTAINER_BYTES = 16 * 1024


class BusLogFormat(StrEnum):
    BLF = "blf"
    ASC = "asc"


def bus_log_path(
    directory: Path, started_unix_s: float, fmt: BusLogFormat, label: str = "controller"
) -> Path:
    """One file per run: <dir>/can-<label>-<UTC start>.<fmt>, beside the session records."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(started_unix_s))
    return directory / f"can-{label}-{stamp}.{fmt.value}"


class BusLog:
    """Open with `start()`; `stop()` flushes and closes the file (also after a fault)."""

    def __init__(self, can_settings: CanSettings, path: Path, *, bus: can.BusABC | None = None) -> None:
        suffix = path.suffix.lstrip(".").lower()
        try:
            self.format = BusLogFormat(suffix)
        except ValueError as exc:
            raise ConfigurationError(f"bus log {path}: the file must end in .blf or .asc") from exc
        self.path = path
        self._settings = can_settings
        self._bus = bus
        self._own_bus = bus is None
        self._writer: Any = None
        self._notifier: can.Notifier | None = None

    def start(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self._bus is None:
            try:
                self._bus = can.Bus(
                    interface=self._settings.interface,
                    channel=self._settings.channel,
                    bitrate=self._settings.bitrate,
                )
            except (OSError, can.CanError, ValueError) as exc:
                raise DeviceError(
                    f"bus log: cannot open {self._settings.interface} {self._settings.channel}: {exc}"
                ) from exc
        if self.format is BusLogFormat.BLF:
            self._writer = can.BLFWriter(str(self.path), max_container_size=BLF_CONTAINER_BYTES)
        else:
            self._writer = can.ASCWriter(str(self.path))
        self._notifier = can.Notifier(self._bus, [self._writer], timeout=0.1)
        logger.info("CAN bus log: %s", self.path)

    def stop(self) -> None:
        if self._notifier is not None:
            self._notifier.stop()  # stops its listeners too: the writer flushes and closes
            self._notifier = None
            self._writer = None
        if self._own_bus and self._bus is not None:
            self._bus.shutdown()
            self._bus = None
