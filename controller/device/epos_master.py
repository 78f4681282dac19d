"""`EposMaster`: the controller's side of the CANopen link to one EPOS 24/5 (canopen Network + RemoteNode).

Boot (blocking, before the loop): NMT reset communication, wait for boot-up, disable voltage, write
every drive parameter by SDO and read it back (a mismatch raises DriveConfigurationMismatch and
leaves the drive disabled), map the PDOs and read the mapping back, NMT start.

Loop (never blocks, no SDO): `write_command()` queues RPDO1 (controlword, velocity set-point);
`sync()` sends the queued RPDO1, the controller heartbeat when due and the SYNC, in this order, as
one burst (controller/device/frame_burst.py), and the drive applies the RPDO1 at that SYNC; the drive
answers with TPDO1 (statusword, motor position, current) and TPDO2 (motor velocity, output encoder);
`read_feedback()` returns the newest set and says whether it answers the latest SYNC; `step()`
moves the CiA 402 state machine one transition towards a requested state. `quick_stop_now()` sends
its RPDO1 at once, from any thread, and leaves it queued for the next SYNC as well.

The controller heartbeat is sent from `sync()` on purpose: if the loop stops, the heartbeat stops,
and the drive's consumer (0x1016) stops the motor.
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
import canopen

from controller.device import epos_objects as obj
from controller.device.cia402 import Command, DriveState, command_towards, decode_statusword
from controller.device.drive_configuration import DriveConfiguration
from controller.device.drive_io import DriveCommand, DriveFeedback, DriveIO
from controller.device.drive_profile import EPOS24, DriveProfile
from controller.device.epos_objects import EposErrorCode
from controller.device.frame_burst import Frame, FrameBurst, frame_burst
from controller.device.optional_objects import (
    OptionalOutcome,
    write_optional,
)
from controller.device.pdo_layout import pdo_layout
from controller.device.sdo_config import SdoConfiguration
from controller.errors import (
    CommandRejected,
    DeviceError,
    DriveConfigurationMismatch,
    DriveTimeout,
)
from controller.records import builder
from controller.settings import CanSettings

logger = logging.getLogger(__name__)

Clock = Callable[[], float]

#: TPDO1 and TPDO2 contents (each at most 64 bits), RPDO1 contents, of the EPOS 24/5; another drive's
#: come from its DriveProfile (drive_profile.py).
TPDO1_OBJECTS: tuple[obj.ObjectAddress, ...] = EPOS24.tpdo1_objects()
TPDO2_OBJECTS: tuple[obj.ObjectAddress, ...] = EPOS24.tpdo2_objects()
RPDO1_OBJECTS: tuple[obj.ObjectAddress, ...] = EPOS24.rpdo1_objects()

#: DriveFeedback without its frozen dataclass's per-field setattr: one per TPDO set (records.builder).
_make_feedback = builder(DriveFeedback)


@dataclass(frozen=True, slots=True)
class DriveFaultReport:
    """One EMCY from the drive, decoded."""

    code: EposErrorCode | int
    error_register: int
    timestamp_s: float  # controller clock

    @property
    def name(self) -> str:
        return self.code.name if isinstance(self.code, EposErrorCode) else f"UNKNOWN_0x{self.code:04X}"


@dataclass
class _Latest:
    statusword: int = 0
    motor_position_counts: int = 0
    current_ma: int = 0
    motor_velocity_rpm: int = 0
    output_position_counts: int = 0
    tpdo1_sync: int = -1  # SYNC number each TPDO answered
    tpdo2_sync: int = -1
    timestamp_s: float = 0.0
    drive_state: DriveState = DriveState.NOT_READY_TO_SWITCH_ON  # decoded once per statusword
    # The fresh DriveFeedback of a complete set (both TPDOs answering one SYNC), built by the receive
    # thread as the set completes, so that the loop's read is a lookup; None until then.
    complete: DriveFeedback | None = None
    faults: list[DriveFaultReport] = field(default_factory=list)
    emcy_codes: tuple[int, ...] = ()  # int(code) of each of `faults`, kept so a read costs nothing


class EposMaster(SdoConfiguration):
    """DriveIO over CANopen to one EPOS. Open, `boot()`, then call `sync()` once a tick."""

    def __init__(
        self,
        can_settings: CanSettings,
        config: DriveConfiguration | None = None,
        *,
        clock: Clock = time.monotonic,
        bus: can.BusABC | None = None,
        sdo_timeout_s: float = 0.3,
        profile: DriveProfile = EPOS24,
    ) -> None:
        self._settings = can_settings
        self.profile = profile
        # 0x6078 per unit: 1 mA (EPOS), or the rated current / 1000 (CiA 402, set at boot).
        self._ma_per_current_unit = 1.0
        self._config = config or DriveConfiguration()
        self._clock = clock
        self._lock = threading.Lock()
        self._tx_lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)
        self._latest = _Latest()
        self._sync_count = 0
        self._controlword = int(Command.DISABLE_VOLTAGE)
        self._target_velocity_rpm = 0
        self._pending_reset = 0
        self._heartbeat_enabled = True
        self._last_heartbeat_sent_s = -math.inf
        self._drive_heartbeat_s: float | None = None
        self._drive_nmt_state: int | None = None
        self._bootup = threading.Event()
        #: Optional boot writes the drive lacked at the last boot (optional_objects.py).
        self.skipped_parameters: tuple[str, ...] = ()
        # canopen's own annotations are partial; both are used through their documented API only.
        self.network: Any = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.1  # a short receive timeout: shutdown in 0.1 s, not 1 s
        self.node: Any = canopen.RemoteNode(can_settings.node_id, str(profile.eds_path()))
        self.node.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
        self.network.add_node(self.node)
        self.node.nmt.add_heartbeat_callback(self._on_drive_heartbeat)
        self.node.emcy.add_callback(self._on_emcy)
        self.node.tpdo[1].add_callback(self._on_tpdo1)
        self.node.tpdo[2].add_callback(self._on_tpdo2)
        self._own_bus = bus is None
        self._booted = False  # RPDO1 is mapped only by boot()
        # Per-tick fast paths, set by boot() once the mapping is written and read back.
        self._rpdo1: Any = None
        self._rpdo1_cob_id = 0
        self._rpdo1_layout: struct.Struct | None = None
        self._tpdo1_layout: struct.Struct | None = None
        self._tpdo2_layout: struct.Struct | None = None
        self._burst: FrameBurst | None = None  # set by open()
        self._pending_rpdo: Frame | None = None  # RPDO1 queued by write_command for the next SYNC
        # NMT state operational (0x05) on the master's heartbeat COB-ID (CiA 301 sec. 7.2.8.3.2.2).
        self._heartbeat_frame: Frame = (0x700 + self._config.controller_node_id, bytes([0x05]))
        self._sync_frame: Frame = (int(self.network.sync.cob_id), b"")  # SYNC without counter
        self._heartbeat_period_s = self._config.controller_heartbeat_ms / 1000.0 - 1e-6

    # ------------------------------------------------------------------ connection and boot

    def open(self) -> None:
        """Connect to the bus named by CanSettings (or the bus given to the constructor)."""
        try:
            if self._own_bus:
                self.network.connect(
                    interface=self._settings.interface,
                    channel=self._settings.channel,
                    bitrate=self._settings.bitrate,
                )
            else:
                self.network.connect()
        except (OSError, can.CanError, ValueError) as exc:
            raise DeviceError(
                f"cannot open the CAN bus interface={self._settings.interface!r} "
                f"channel={self._settings.channel!r}: {exc}"
            ) from exc
        self._burst = frame_burst(self.network)

    def close(self) -> None:
        """Leave the bus. The drive is not told: its heartbeat consumer stops the motor."""
        self.network.disconnect()

    def boot(self, timeout_s: float = 2.0) -> None:
        """Reset, configure and verify the drive, then start PDO exchange (NMT operational)."""
        self._booted = False
        self._bootup.clear()
        self.node.nmt.send_command(0x82)  # reset communication
        if not self._bootup.wait(timeout_s):
            raise DriveTimeout(f"drive {self.node.id} sent no boot-up within {timeout_s} s")
        try:
            self._sdo_write(obj.CONTROLWORD, int(Command.DISABLE_VOLTAGE), "controlword")
            for address, value, name in self._config.parameters(self.profile):
                self._write_verified(address, value, name)
            if self.profile.current_in_per_mille:
                self._ma_per_current_unit = self._config.continuous_current_limit_ma / 1000.0
            skipped: list[str] = []
            for parameter in self._config.optional(self.profile):
                if write_optional(self.node.sdo, parameter) is OptionalOutcome.ABSENT:
                    logger.warning("drive %d has no %s: not written", self.node.id, parameter.label())
                    skipped.append(parameter.label())
            self.skipped_parameters = tuple(skipped)
            self._configure_pdos()
        except DriveConfigurationMismatch:
            self._leave_disabled()
            raise
        self._controlword = int(Command.DISABLE_VOLTAGE)
        self._target_velocity_rpm = 0
        with self._tx_lock:
            self._pending_rpdo = None
        self._rpdo1 = self.node.rpdo[1]
        self._rpdo1_cob_id = int(self._rpdo1.cob_id)
        self._rpdo1_layout = pdo_layout(self._rpdo1)
        self._tpdo1_layout = pdo_layout(self.node.tpdo[1])
        self._tpdo2_layout = pdo_layout(self.node.tpdo[2])
        self._booted = True
        self.node.nmt.send_command(0x01)  # start: PDOs from now on

    def _leave_disabled(self) -> None:
        try:
            self._sdo_write(obj.CONTROLWORD, int(Command.DISABLE_VOLTAGE), "controlword")
        except (DriveConfigurationMismatch, DriveTimeout):
            logger.warning("could not disable the drive after a configuration mismatch")

    def sync(self) -> None:
        """Send the queued RPDO1, the controller heartbeat when due, then SYNC. Call once per tick."""
        burst = self._burst
        if burst is None:
            raise DeviceError("not connected: call open() before sync()")
        now = self._clock()
        # One lock around taking the queued RPDO1 and sending: a quick stop from another thread goes
        # either before this burst (and is what it carries) or after it (and is queued for the next).
        with self._tx_lock:
            pending = self._pending_rpdo
            self._pending_rpdo = None
            frames: list[Frame] = [] if pending is None else [pending]
            if self._heartbeat_enabled and now - self._last_heartbeat_sent_s >= self._heartbeat_period_s:
                frames.append(self._heartbeat_frame)
                self._last_heartbeat_sent_s = now
            frames.append(self._sync_frame)
            with self._lock:
                self._sync_count += 1
            burst.send(frames)

    def read_feedback(self) -> DriveFeedback:
        with self._lock:
            complete = self._latest.complete
            if complete is not None and self._is_fresh():
                return complete
            return self._feedback()

    def wait_feedback(self, timeout_s: float) -> DriveFeedback:
        """Block until the set answering the latest SYNC is in, or timeout (then not fresh).

        For start-up, tests and benches, not for the loop.
        """
        with self._arrived:
            self._arrived.wait_for(self._is_fresh, timeout_s)
            return self._feedback()

    def write_command(self, command: DriveCommand) -> None:
        """Queue RPDO1 for the next `sync()`, which the drive applies. Refuses non-integers, clamps the
        velocity."""
        cw = command.controlword
        rpm = command.target_velocity_rpm
        if not isinstance(cw, int) or not 0 <= cw <= 0xFFFF:
            raise CommandRejected(
                f"controlword={cw!r} must be an integer in [0, 0xFFFF]", field="controlword"
            )
        if not isinstance(rpm, int):
            raise CommandRejected(
                f"target_velocity_rpm={rpm!r} must be an integer", field="target_velocity_rpm"
            )
        limit = self._config.max_velocity_rpm
        rpm = max(-limit, min(limit, rpm))
        frame = self._rpdo_frame(cw, rpm)
        with self._lock:
            self._controlword = cw
            self._target_velocity_rpm = rpm
        with self._tx_lock:
            self._pending_rpdo = frame

    def quick_stop_now(self) -> None:
        """Send quick stop (velocity 0) at once, from any thread; the drive acts at the next SYNC.

        It also replaces a queued RPDO1, so the next `sync()` repeats the quick stop rather than
        the command the loop queued before it.

        The drive ramps down at 0x6085 and then disables (quick stop option code 2). From a state
        without power the same controlword leads to switch on disabled, which is as safe.
        """
        with self._lock:
            self._controlword = int(Command.QUICK_STOP)
            self._target_velocity_rpm = 0
            self._pending_reset = 0
        if not self._booted:
            logger.warning("quick stop before boot: the drive was never enabled by this master")
            return
        frame = self._rpdo_frame(int(Command.QUICK_STOP), 0)
        burst = self._burst
        if burst is None:  # booted on a network connected without open(): nothing to send through
            raise DeviceError("not connected: call open() before quick_stop_now()")
        with self._tx_lock:
            self._pending_rpdo = frame
            burst.send((frame,))

    def _rpdo_frame(self, controlword: int, velocity_rpm: int) -> Frame:
        """RPDO1 as a frame: (controlword, velocity mode setting), the order of RPDO1_OBJECTS read back
        at boot, packed in one go (never mixing two commands: each frame is built whole)."""
        layout = self._rpdo1_layout
        if not self._booted or layout is None:
            raise DeviceError("the drive is not booted: call boot() before sending commands")
        try:
            data = layout.pack(controlword, velocity_rpm)
        except struct.error as exc:  # out of the mapped objects' range
            raise CommandRejected(
                f"RPDO1 ({controlword}, {velocity_rpm}): {exc}", field="controlword"
            ) from exc
        return (self._rpdo1_cob_id, data)

    @property
    def controlword(self) -> int:
        """The controlword `step()` chose last (send it with `write_command`)."""
        return self._controlword  # one reference, replaced whole: no lock needed to read it

    @property
    def state(self) -> DriveState:
        return self._latest.drive_state  # decoded by the receive thread as the statusword arrives

    def step(self, target: DriveState) -> DriveState:
        """Choose the controlword one transition closer to `target`; returns the state the drive reports.

        Never blocks and sends nothing: the caller sends `controlword` with its next `write_command`.
        A pending `reset_fault()` takes two calls (bit 7 must rise).
        """
        with self._lock:
            current = self._latest.drive_state
            if current is not DriveState.FAULT and self._pending_reset == 2:
                self._pending_reset = 0  # nothing to reset: do not drop the voltage for nothing
            if self._pending_reset == 2:
                self._controlword = int(Command.DISABLE_VOLTAGE)
                self._pending_reset = 1
            elif self._pending_reset == 1:
                self._controlword = int(Command.FAULT_RESET)
                self._pending_reset = 0
            else:
                command = command_towards(current, target)
                if command is not None:
                    self._controlword = int(command)
                elif current is target and target is DriveState.OPERATION_ENABLED:
                    self._controlword = int(Command.ENABLE_OPERATION)
            return current

    def reset_fault(self) -> None:
        """Ask for a fault reset (a rising edge of controlword bit 7) over the next two `step()` calls."""
        with self._lock:
            self._pending_reset = 2

    def drive_to(self, target: DriveState, timeout_s: float = 1.0, velocity_rpm: int = 0) -> DriveState:
        """Blocking helper for start-up and tests: tick until the drive reports `target`."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.sync()
            feedback = self.wait_feedback(self._config.loop_period_s * 4)
            state = decode_statusword(feedback.statusword)
            if state is target and self._pending_reset == 0:
                return state
            if time.monotonic() > deadline:
                raise DriveTimeout(f"drive stayed in {state.value}, wanted {target.value}")
            self.step(target)
            self.write_command(DriveCommand(self.controlword, velocity_rpm))

    # ------------------------------------------------------------------ monitoring

    def stop_heartbeat(self) -> None:
        """Stop the controller heartbeat (the drive's consumer reacts). For tests and orderly exit."""
        self._heartbeat_enabled = False

    def start_heartbeat(self) -> None:
        self._heartbeat_enabled = True

    @property
    def last_heartbeat_sent_s(self) -> float:
        """When `sync()` last sent the controller heartbeat (controller clock; -inf if never)."""
        return self._last_heartbeat_sent_s

    def time_since_drive_heartbeat_s(self) -> float:
        last = self._drive_heartbeat_s  # one reference, replaced whole by the receive thread
        return math.inf if last is None else self._clock() - last

    @property
    def drive_nmt_state(self) -> int | None:
        with self._lock:
            return self._drive_nmt_state

    def pdo_age_s(self) -> float:
        """Time since the newest complete TPDO set arrived."""
        with self._lock:
            if self._latest.tpdo1_sync < 0:
                return math.inf
            return self._clock() - self._latest.timestamp_s

    @property
    def faults(self) -> tuple[DriveFaultReport, ...]:
        """Every EMCY received since open, oldest first (error resets included, code 0)."""
        with self._lock:
            return tuple(self._latest.faults)

    @property
    def emcy_codes(self) -> tuple[int, ...]:
        """The code of every EMCY since open, oldest first, 0 for error resets (grows only)."""
        return self._latest.emcy_codes  # an immutable tuple, replaced whole by the receive thread

    @property
    def active_fault(self) -> DriveFaultReport | None:
        """The newest EMCY if no error reset came after it."""
        with self._lock:
            for report in reversed(self._latest.faults):
                return None if report.code == EposErrorCode.NO_ERROR else report
            return None

    # ------------------------------------------------------------------ callbacks (notifier thread)

    def _is_fresh(self) -> bool:
        latest = self._latest
        return latest.tpdo1_sync == self._sync_count and latest.tpdo2_sync == self._sync_count

    def _feedback(self) -> DriveFeedback:
        latest = self._latest
        return _make_feedback(
            statusword=latest.statusword,
            motor_position_counts=latest.motor_position_counts,
            motor_velocity_rpm=latest.motor_velocity_rpm,
            output_position_counts=latest.output_position_counts,
            current_ma=latest.current_ma,
            timestamp_s=latest.timestamp_s,
            fresh=self._is_fresh(),
        )

    def _on_tpdo1(self, pdo: Any) -> None:
        layout = self._tpdo1_layout
        if layout is None or len(pdo.data) != layout.size:
            return  # before boot, or a frame of the wrong length: not a feedback set
        # TPDO1_OBJECTS order: statusword, position actual, current actual.
        statusword, position, current = layout.unpack_from(pdo.data)
        if self._ma_per_current_unit != 1.0:
            current = round(current * self._ma_per_current_unit)
        state = decode_statusword(statusword)
        with self._arrived:
            latest = self._latest
            latest.statusword, latest.motor_position_counts, latest.current_ma = statusword, position, current
            latest.drive_state = state
            latest.tpdo1_sync = self._sync_count
            latest.timestamp_s = self._clock()
            self._set_complete(latest)
            self._arrived.notify_all()

    def _on_tpdo2(self, pdo: Any) -> None:
        layout = self._tpdo2_layout
        if layout is None or len(pdo.data) != layout.size:
            return
        # TPDO2_OBJECTS order: velocity actual, output encoder.
        velocity, output = layout.unpack_from(pdo.data)
        with self._arrived:
            latest = self._latest
            latest.motor_velocity_rpm, latest.output_position_counts = velocity, output
            latest.tpdo2_sync = self._sync_count
            latest.timestamp_s = self._clock()
            self._set_complete(latest)
            self._arrived.notify_all()

    def _set_complete(self, latest: _Latest) -> None:
        """With the lock held: the set's DriveFeedback once both TPDOs answered the same SYNC."""
        if latest.tpdo1_sync == latest.tpdo2_sync == self._sync_count:
            latest.complete = self._feedback()
        else:
            latest.complete = None

    def _on_drive_heartbeat(self, state: int) -> None:
        with self._lock:
            self._drive_heartbeat_s = self._clock()
            self._drive_nmt_state = state
        if state == 0:
            self._bootup.set()

    def _on_emcy(self, error: Any) -> None:
        report = DriveFaultReport(EposErrorCode.decode(int(error.code)), int(error.register), self._clock())
        with self._lock:
            self._latest.faults.append(report)
            self._latest.emcy_codes = (*self._latest.emcy_codes, int(report.code))


def _implements_drive_io(master: EposMaster) -> DriveIO:
    # Static check only: mypy verifies EposMaster satisfies the DriveIO protocol.
    return master
