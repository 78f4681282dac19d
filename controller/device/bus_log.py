"""A log of every CAN frame on the drive's bus, in python-can's own formats (BLF or ASC).

The log listens on a bus of its own on the master's channel (a second socket on SocketCAN, a second
python-can-remote client, a second virtual bus), so it sees the master's frames and the drive's alike
and never touches the control loop's bus or thread: python-can's `Notifier` thread hands each frame
to python-can's writer. Nothing is ever sent on it. Files open with `can.LogReader` (and Vector's
tools for BLF) for incident review and replay.

BLF is written in compressed containers; the container is kept small (16 KiB) so that a killed
process loses only the open container and the file's buffer: about 1000 frames, a second of Genu's
traffic at 200 Hz (tests/controller/device/test_bus_log.py kills a writer). One file per controller
run, and one per session (`SessionBusLog`): the run log's listening bus also hands every frame to
the session's own writer, which opens on OPEN_SESSION and closes on CLOSE_SESSION, named for the
session (`session_bus_log_path`); a worker thread opens and closes the files, never the loop.
"""

from __future__ import annotations

import copy
import logging
import queue
import re
import threading
import time
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path
from typing import Any

import can
from can.util import channel2int

from controller.errors import ConfigurationError, DeviceError
from controller.settings import CanSettings

logger = logging.getLogger(__name__)

#: BLF container size: what a crash can lose.
BLF_CONTAINER_BYTES = 16 * 1024


class _Fanout(can.Listener):
    """The bus log's listeners behind one, so that a stop can hand them the frames still queued."""

    #: Bound on the frames drained at a stop, so a busy bus cannot hold the stop up.
    MAX_DRAINED_FRAMES = 100_000

    def __init__(self, listeners: list[can.Listener]) -> None:
        self._listeners = listeners

    def on_message_received(self, msg: can.Message) -> None:
        for listener in self._listeners:
            listener.on_message_received(msg)

    def stop(self) -> None:
        """Called by the Notifier: the listeners stay open until `close()`, after the drain."""

    def drain(self, bus: can.BusABC) -> None:
        for _ in range(self.MAX_DRAINED_FRAMES):
            msg = bus.recv(timeout=0.0)
            if msg is None:
                return
            self.on_message_received(msg)

    def close(self) -> None:
        for listener in self._listeners:
            listener.stop()


class BusLogFormat(StrEnum):
    BLF = "blf"
    ASC = "asc"


def bus_log_path(
    directory: Path, started_unix_s: float, fmt: BusLogFormat, label: str = "controller"
) -> Path:
    """One file per run: <dir>/can-<label>-<UTC start>.<fmt>, beside the session records."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(started_unix_s))
    return directory / f"can-{label}-{stamp}.{fmt.value}"


def session_bus_log_path(directory: Path, session_id: str, opened_unix_s: float, fmt: BusLogFormat) -> Path:
    """<dir>/can-session-<session id>-<UTC open>.<fmt>: a session reopened by a restarted controller
    (the backend resumes it) gets a second file beside the first."""
    if not re.fullmatch(r"[A-Za-z0-9_.:-]{1,64}", session_id):
        raise ConfigurationError(f"session={session_id!r}: not a session id (1 to 64 of A-Z a-z 0-9 _.:-)")
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(opened_unix_s))
    return directory / f"can-session-{session_id.replace(':', '_')}-{stamp}.{fmt.value}"


class _BlfWriter(can.BLFWriter):
    """BLF keeps a channel number of 16 bits, taken from the trailing digits of the channel's name:
    a name such as a virtual bus's "genu-<uuid>" may end in more digits than that. A log holds one
    bus, so such a frame is written on the file's own channel."""

    def on_message_received(self, msg: can.Message) -> None:
        number = channel2int(msg.channel)
        if number is not None and not 0 <= number < 0xFFFF:
            msg = copy.copy(msg)
            msg.channel = None
        super().on_message_received(msg)


def _writer(path: Path, fmt: BusLogFormat) -> Any:
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt is BusLogFormat.BLF:
        return _BlfWriter(str(path), max_container_size=BLF_CONTAINER_BYTES)
    return can.ASCWriter(str(path))


class SessionBusLog(can.Listener):
    """The frames of the session open on the controller, in a file of its own.

    A listener of the run log's `Notifier`: `open()` and `close()` are called on the loop thread
    (OPEN_SESSION, CLOSE_SESSION) and only swap references under a lock held for one frame at most;
    the thread "genu-session-log" creates and closes the files, so a file system that stalls never
    stalls the tick. The frames the log hears between `open()` and `close()` go in: until the
    thread has the file open they wait in memory, so a late thread loses none of them.
    """

    def __init__(self, directory: Path, fmt: BusLogFormat) -> None:
        self.directory = directory
        self.format = fmt
        #: The open session's file, "" between sessions (STATUS names it: `session_bus_log`).
        self.path = ""
        self._lock = threading.Lock()  # held while one frame is written or a reference swapped
        #: The open session's frames until its file is open; its identity marks the session.
        self._pending: list[can.Message] | None = None
        self._writer: Any = None
        #: Work for the thread, in order; None ends it.
        self._jobs: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._stopped = False
        self._thread = threading.Thread(target=self._work, name="genu-session-log", daemon=True)
        self._thread.start()

    def open(self, session_id: str, opened_unix_s: float) -> Path:
        """Start the session's file (after closing any other); returns its path."""
        path = session_bus_log_path(self.directory, session_id, opened_unix_s, self.format)
        self.close()
        session: list[can.Message] = []
        with self._lock:
            self.path = str(path)
            self._pending = session
        self._jobs.put(lambda: self._open_file(path, session))
        return path

    def close(self) -> None:
        """Close the session's file: no frame after this call goes in."""
        with self._lock:
            self.path = ""
            self._pending = None
            old, self._writer = self._writer, None
        if old is not None:
            self._jobs.put(old.stop)  # flushes and closes the file

    def wait_idle(self, timeout_s: float = 5.0) -> None:
        """Until the queued opens and closes are done (tests)."""
        done = threading.Event()
        self._jobs.put(done.set)
        done.wait(timeout_s)

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            writer = self._writer
            if writer is not None:
                writer.on_message_received(msg)
            elif self._pending is not None:
                self._pending.append(msg)

    def stop(self) -> None:
        """Close any open file and end the thread (the Notifier calls it when the run log stops)."""
        if self._stopped:
            return
        self._stopped = True
        self.close()
        self._jobs.put(None)
        self._thread.join(5.0)

    def _open_file(self, path: Path, session: list[can.Message]) -> None:
        try:
            writer = _writer(path, self.format)
        except OSError as exc:
            logger.error("session CAN log %s could not be opened: %s", path, exc)
            return
        while True:  # what came before the file was open, in batches taken under the lock
            with self._lock:
                batch = session[:]
                session.clear()
                if not batch:
                    current = self._pending is session
                    if current:
                        self._writer = writer
                        self._pending = None
                    break
            for msg in batch:
                writer.on_message_received(msg)
        if not current:  # closed while the file was being opened: it holds what came until then
            writer.stop()
        logger.info("session CAN log: %s", path)

    def _work(self) -> None:
        while (job := self._jobs.get()) is not None:
            job()


class BusLog:
    """Open with `start()`; `stop()` flushes and closes the file (also after a fault)."""

    def __init__(
        self,
        can_settings: CanSettings,
        path: Path,
        *,
        bus: can.BusABC | None = None,
        sessions: SessionBusLog | None = None,
    ) -> None:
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
        self._listeners = _Fanout([])
        self.sessions = sessions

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
        self._writer = _writer(self.path, self.format)
        listeners: list[can.Listener] = [self._writer]
        if self.sessions is not None:
            listeners.append(self.sessions)
        self._listeners = _Fanout(listeners)
        self._notifier = can.Notifier(self._bus, [self._listeners], timeout=0.1)
        logger.info("CAN bus log: %s", self.path)

    def stop(self) -> None:
        if self._notifier is not None:
            self._notifier.stop()  # joins its reader thread; the fanout keeps its listeners open
            self._notifier = None
            if self._bus is not None:
                # Frames already received but not yet read belong in the log too (the last ones
                # before a stop are the ones an incident review needs).
                self._listeners.drain(self._bus)
            self._listeners.close()  # the writer flushes and closes
            self._writer = None
        if self._own_bus and self._bus is not None:
            self._bus.shutdown()
            self._bus = None
