"""`SimulatedEpos`: a Maxon EPOS 24/5 as a CANopen node (canopen.LocalNode on epos24.eds).

What canopen's LocalNode gives: an SDO server on the object dictionary, PDO map objects, an EMCY
producer. What it does not do, this module and its bases (SimRealtimeNode in sim_realtime.py,
SimCanopenNode in sim_canopen.py, SimDriveModel in sim_drive_model.py) add: range checks with the
right SDO aborts, TPDOs sent on SYNC and RPDOs applied on SYNC, NMT reset with boot-up, a
heartbeat producer and consumer on the simulated clock, the CiA 402 state machine driving the power
stage and velocity set-point of a `DrivePhysics`, drive-side current and velocity limits, EMCY with
EPOS error codes, error history, fault injection, and the drive against a clock.

Time: every timer reads the injected clock `now()`. `advance(dt_s)` steps the physics and the timers
by dt_s (tests step it; the fake clock must move by the same dt); `run_realtime()` does the same
against the wall clock in the simulator process (sim_realtime.py).
"""

from __future__ import annotations

import logging
import math
import random
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any, cast

import can
import canopen
from canopen import objectdictionary

from controller.contract.enums import SimFault
from controller.device import epos_objects as obj
from controller.device.cia402 import DriveState
from controller.device.drive_profile import EPOS24, DriveProfile
from controller.device.epos_objects import EposErrorCode
from controller.device.identity import mark_simulated
from controller.device.sim_bus import FaultyNetwork, LinkFaults
from controller.device.sim_canopen import NmtState, SyncTpdo
from controller.device.sim_drive_model import (
    PatientPhysics,
    PosturePhysics,
    SpringBreakablePhysics,
    TorqueTruthPhysics,
)
from controller.device.sim_realtime import FrameDelivery, SimRealtimeNode
from controller.device.torque_sensor import SimulatedTorqueSensor
from controller.errors import CommandRejected, ConfigurationError
from controller.modes import PatientBehaviour
from controller.plant.interface import DrivePhysics
from controller.plant.leg import THIGH_STANDING_RAD
from controller.plant.patient import STANDING_BEHAVIOURS, Patient, make_patient, patient_parameters
from controller.plant.stand_up import STAND_UP_S, STANDING_TOLERANCE_RAD, sit_to_stand

logger = logging.getLogger(__name__)

Clock = Callable[[], float]

#: `value` of a fault injected without one.
_DEFAULT_VALUE: dict[SimFault, float] = {
    SimFault.DROP_FRAMES: 0.2,
    SimFault.DELAY_FRAMES: 0.005,
    SimFault.MOTOR_ENCODER_JUMPING: 500.0,
    SimFault.OUTPUT_ENCODER_JUMPING: 50.0,
}


@dataclass(frozen=True, slots=True)
class SimStatus:
    nmt_state: str
    drive_state: str
    power_stage_on: bool
    error_code: int  # newest active error, 0 when none
    error_name: str
    faults_injected: tuple[str, ...]
    velocity_demand_rpm: float
    motor_velocity_rpm: float
    motor_position_counts: int
    output_position_counts: int
    current_a: float
    heartbeat_consumer_ok: bool
    sim_time_s: float
    #: The simulated patient's behaviour; "" for another model (an imposed test motion) or none.
    patient_behaviour: str
    #: The simulator's wall clock (time.time()) when it read this status: an observer in another
    #: process times the drive by it, not by when the reply reached it (late on a loaded machine).
    unix_time_s: float = 0.0
    #: Ground truth of the physics, for observers that must not trust the controller (the stop
    #: reactions bench): the spring's torque on the knee and the knee angle; NaN if the physics
    #: has no spring or leg.
    spring_torque_nm: float = math.nan
    knee_angle_rad: float = math.nan
    #: How long the power stage had been off (no current) when this status was read, on the drive's
    #: clock; NaN while it is on or before it first switched off. An observer that reads late still
    #: learns when the current went to zero: at unix_time_s minus this.
    power_stage_off_for_s: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.__slots__}


class SimulatedEpos(SimRealtimeNode):
    """The simulated EPOS 24/5 on a CAN bus.

    `bus` is any python-can bus (virtual in tests); the simulator process's is a genu_direct bus
    (direct_bus.py), whose senders hand the frames over (`FrameDelivery.SENDER_THREAD`). The node
    owns `physics`; call `start()` once, then `advance()` or `run_realtime()`.
    """

    def __init__(
        self,
        bus: can.BusABC,
        physics: DrivePhysics,
        *,
        node_id: int = 1,
        clock: Clock = time.monotonic,
        drive_rate_hz: float = 1000.0,
        seed: int = 0,
        torque_sensor_node_id: int = 0,
        profile: DriveProfile = EPOS24,
        present_as_real_drive: bool = False,
    ) -> None:
        if not 1 <= node_id <= 127:
            raise ConfigurationError(f"node_id={node_id} must lie in 1..127")
        if not 100.0 <= drive_rate_hz <= 20000.0:
            raise ConfigurationError(f"drive_rate_hz={drive_rate_hz} must lie in [100, 20000] Hz")
        self._clock = clock
        self._physics = physics
        self._patient: object = getattr(physics, "patient", None)  # whose behaviour STATUS names
        # The drive updates set-point and supervision at this rate (the EPOS velocity loop runs at
        # 1 kHz); the physics may sub-step further inside `step`.
        self._physics_dt_s = 1.0 / drive_rate_hz
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self.network = FaultyNetwork(bus, clock, seed)
        self.network.NOTIFIER_CYCLE = 0.1  # a short receive timeout: shutdown in 0.1 s, not 1 s
        # canopen's own annotations are partial; the node is used through its documented API only.
        self.profile = profile
        self._node: Any = cast(Any, canopen.LocalNode(node_id, str(profile.eds_path())))
        self._od_vars: dict[tuple[int, int], objectdictionary.ODVariable] = {}
        self._decoded: dict[tuple[int, int], tuple[bytes | None, Any]] = {}
        if present_as_real_drive:
            # Test-only (`genu sim --test-only-present-as-real-drive`): the node keeps the identity of
            # its EDS (maxon's vendor id, "EPOS", serial 0), as a real drive answers, so that tests can
            # show what the backend refuses on a real device (docs/safety.md, "The device says what it is").
            logger.warning("this simulated drive presents itself as a real drive (test-only)")
        else:
            mark_simulated(self._node)  # says on the bus that it is the simulator (identity.py)
        self.network.add_node(self._node)
        # NMT and heartbeat run on the simulated clock here, not on canopen's wall-clock threads.
        self.network.unsubscribe(0, self._node.nmt.on_command)
        self._node._write_callbacks.remove(self._node.nmt.on_write)
        self._node.add_write_callback(self._on_write)
        # The measured objects are written when read (SDO, `value()`) and at each SYNC before the
        # TPDOs sample them, not after every 1 ms drive step: that write was two thirds of a step.
        self._node.add_read_callback(self._on_read)
        self._sampling_tpdos = False
        self._realtime_last_s: float | None = None  # while run_realtime runs: the last advance's time
        self._step_end_s: float | None = None  # while advance steps: the clock's instant of this step
        # CiA 301: a node in STOPPED answers no SDO (only NMT and heartbeat): the server is gated.
        self.network.unsubscribe(self._node.sdo.rx_cobid, self._node.sdo.on_request)
        self.network.subscribe(self._node.sdo.rx_cobid, self._on_sdo_request)
        self.network.subscribe(0, self._on_nmt)
        self._sync_cob_id = 0x80
        self.network.subscribe(self._sync_cob_id, self._on_sync)
        for rpdo in self._node.rpdo.map.values():
            rpdo.add_callback(self._on_rpdo)
        # The bench's reference torque sensor, a node of its own on this bus (device/torque_sensor.py).
        self._torque_sensor: SimulatedTorqueSensor | None = None
        if torque_sensor_node_id:
            if torque_sensor_node_id == node_id or not isinstance(physics, TorqueTruthPhysics):
                raise ConfigurationError(
                    f"torque_sensor_node_id={torque_sensor_node_id}: needs its own node id and "
                    "physics that know the true spring torque"
                )
            truth = physics
            self._torque_sensor = SimulatedTorqueSensor(
                self.network, torque_sensor_node_id, lambda: truth.true_spring_torque_nm
            )
        self._rpdo_pending: set[int] = set()
        self._tpdo_last: dict[int, bytes] = {}  # event-driven TPDOs: the data each sent last
        self._event_tpdos: list[Any] = []  # enabled TPDOs of type 254/255, found at each PDO reload
        self._sync_tpdos: list[SyncTpdo] = []  # enabled TPDOs of type 1-240, found at each PDO reload
        # 0x606C's step in rpm (0: as measured), kept current by writes to 0x2008 / 0x2210.
        self._velocity_step_rpm = 0.0
        self._velocity_step_dirty = True
        self._pdo_dirty = True
        self._sync_count = 0

        self.nmt_state = NmtState.INITIALISING
        self.drive_state = DriveState.NOT_READY_TO_SWITCH_ON
        self._controlword = 0
        self._demand_rpm = 0.0
        self._limited = False
        self._power_on = False
        self._power_off_at_s: float | None = None
        self._active_errors: list[EposErrorCode] = []
        self._over_current_s = 0.0
        self._current_avg_a = 0.0
        self._velocity_avg_rpm = 0.0
        self._sim_time_s = 0.0
        self._faults: dict[SimFault, float] = {}
        self._frozen_motor: int | None = None
        self._frozen_output: int | None = None
        self._hb_period_s = 0.0
        self._hb_next_s = 0.0
        self._consumer_node = 0
        self._consumer_time_s = 0.0
        self._consumer_last_s: float | None = None
        self._consumer_cob: int | None = None
        self._consumer_tripped = False
        self._init_realtime()

    # ------------------------------------------------------------------ lifecycle

    @property
    def node(self) -> Any:
        """The canopen LocalNode (object dictionary, data store, callbacks), for tests and tools."""
        return self._node

    def start(self, delivery: FrameDelivery = FrameDelivery.NOTIFIER) -> None:
        """Power on: boot-up message, pre-operational, CiA 402 'switch on disabled'.

        `delivery` says which thread hands the received frames to the node (sim_realtime.py):
        canopen's notifier (tests that step `advance`), `run_realtime`'s own thread, or the sending
        thread of a genu_direct bus (the simulator process: no thread woken per frame)."""
        self._connect(delivery)
        with self._lock:
            self._boot(reset_application=True)
        self._start_receiving()

    def close(self) -> None:
        with self._lock:
            self._set_power(False)
        self.network.disconnect()

    # ------------------------------------------------------------------ trainee and test actions

    def inject(self, fault: SimFault, value: float | None = None) -> None:
        """Start a fault; `value` as SimFault documents. Drive-detected faults raise EMCY at once."""
        if value is None:
            value = _DEFAULT_VALUE.get(fault, 1.0)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise CommandRejected(f"fault value {value!r} must be a finite number", field="value")
        if fault is SimFault.DROP_FRAMES and not 0.0 <= value <= 1.0:
            raise CommandRejected(f"drop probability {value} must lie in [0, 1]", field="value")
        if fault is SimFault.DELAY_FRAMES and not 0.0 <= value <= 1.0:
            raise CommandRejected(f"frame delay {value} s must lie in [0, 1] s", field="value")
        if fault is SimFault.SPRING_BREAK and not isinstance(self._physics, SpringBreakablePhysics):
            raise CommandRejected("this physics cannot simulate a spring break", field="fault")
        with self._lock:
            self._advance_realtime()  # the fault starts now, on the present state
            self._faults[fault] = float(value)
            self._apply_link_faults()
            if fault is SimFault.MOTOR_ENCODER_FROZEN:
                self._frozen_motor = self._physics.motor_position_counts
                self._raise_error(EposErrorCode.POSITION_SENSOR)
            elif fault is SimFault.MOTOR_ENCODER_JUMPING:
                self._raise_error(EposErrorCode.POSITION_SENSOR)
            elif fault is SimFault.OUTPUT_ENCODER_FROZEN:
                self._frozen_output = self._physics.output_position_counts
                self._raise_error(EposErrorCode.AUXILIARY_POSITION_SENSOR)
            elif fault is SimFault.OUTPUT_ENCODER_JUMPING:
                self._raise_error(EposErrorCode.AUXILIARY_POSITION_SENSOR)
            elif fault is SimFault.OVER_CURRENT:
                self._raise_error(EposErrorCode.OVER_CURRENT)
            elif fault is SimFault.FOLLOWING_ERROR:
                self._raise_error(EposErrorCode.FOLLOWING_ERROR)
            elif fault is SimFault.CAN_OVERRUN:
                self._raise_error(EposErrorCode.CAN_OVERRUN)
            elif fault is SimFault.SPRING_BREAK:
                assert isinstance(self._physics, SpringBreakablePhysics)
                self._physics.inject_spring_break()

    def clear(self, fault: SimFault | None = None) -> None:
        """Stop one injected fault (or all). Drive errors stay until a fault reset, as on the EPOS."""
        with self._lock:
            self._advance_realtime()
            cleared = list(self._faults) if fault is None else [fault]
            for item in cleared:
                self._faults.pop(item, None)
                if item is SimFault.SPRING_BREAK and isinstance(self._physics, SpringBreakablePhysics):
                    self._physics.clear_faults()
            if SimFault.MOTOR_ENCODER_FROZEN not in self._faults:
                self._frozen_motor = None
            if SimFault.OUTPUT_ENCODER_FROZEN not in self._faults:
                self._frozen_output = None
            self._apply_link_faults()

    def set_patient_behaviour(
        self, behaviour: PatientBehaviour, params: Mapping[str, float] | None = None
    ) -> None:
        if not isinstance(self._physics, PatientPhysics):
            raise CommandRejected("this physics has no simulated patient", field="behaviour")
        # A treadmill walker stands; one chosen while seated first stands up (patient.STAND_UP_S),
        # rather than being set upright mid-stride with its knee wherever the seat left it.
        posture = self._physics if isinstance(self._physics, PosturePhysics) else None
        rises = (
            behaviour in STANDING_BEHAVIOURS
            and posture is not None
            and abs(posture.thigh_angle_rad - THIGH_STANDING_RAD) > STANDING_TOLERANCE_RAD
        )
        try:
            chosen = patient_parameters(behaviour, params) if params else None
            patient = make_patient(behaviour, sit_to_stand(behaviour, chosen) if rises else chosen)
        except ConfigurationError as exc:
            raise CommandRejected(str(exc), field="params") from None
        if posture is not None and behaviour in STANDING_BEHAVIOURS:
            with self._lock:
                self._advance_realtime()
                posture.set_thigh_angle(THIGH_STANDING_RAD, STAND_UP_S if rises else 0.0)
        self.set_patient(patient)

    def set_patient(self, patient: Patient) -> None:
        """Any patient model, e.g. the drive that imposes a test motion (plant.patient)."""
        if not isinstance(self._physics, PatientPhysics):
            raise CommandRejected("this physics has no simulated patient", field="behaviour")
        with self._lock:
            self._advance_realtime()  # the old patient up to now, the new one from now
            self._physics.set_patient(patient)
            self._patient = patient

    def set_thigh_angle(self, thigh_angle_rad: float) -> None:
        """The patient's posture: thigh from vertical, rad (0 standing, pi/2 seated)."""
        if not isinstance(self._physics, PosturePhysics):
            raise CommandRejected("this physics has no simulated leg", field="thigh_angle_rad")
        if not (math.isfinite(thigh_angle_rad) and 0.0 <= thigh_angle_rad <= math.pi / 2):
            raise CommandRejected(
                f"thigh_angle_rad={thigh_angle_rad}: must lie in [0, {math.pi / 2:.4f}] rad",
                field="thigh_angle_rad",
            )
        with self._lock:
            self._advance_realtime()
            self._physics.set_thigh_angle(thigh_angle_rad)

    def status(self) -> SimStatus:
        with self._lock:
            self._advance_realtime()  # the present, not the last SYNC's or timer's state
            newest = self._active_errors[-1] if self._active_errors else EposErrorCode.NO_ERROR
            return SimStatus(
                nmt_state=self.nmt_state.name,
                drive_state=self.drive_state.value,
                power_stage_on=self._power_on,
                error_code=int(newest),
                error_name=newest.name,
                faults_injected=tuple(f.value for f in self._faults),
                velocity_demand_rpm=self._demand_rpm,
                motor_velocity_rpm=float(self._physics.motor_velocity_rpm),
                motor_position_counts=self._motor_counts(),
                output_position_counts=self._output_counts(),
                current_a=self._current_a(),
                heartbeat_consumer_ok=not self._consumer_tripped,
                sim_time_s=self._sim_time_s,
                unix_time_s=time.time(),
                patient_behaviour=self._patient_behaviour(),
                spring_torque_nm=(
                    float(self._physics.true_spring_torque_nm)
                    if isinstance(self._physics, TorqueTruthPhysics)
                    else math.nan
                ),
                knee_angle_rad=float(getattr(self._physics, "true_knee_angle_rad", math.nan)),
                power_stage_off_for_s=(
                    math.nan if self._power_off_at_s is None else self._clock() - self._power_off_at_s
                ),
            )

    def _patient_behaviour(self) -> str:
        behaviour = getattr(self._patient, "behaviour", None)
        return behaviour.value if isinstance(behaviour, PatientBehaviour) else ""

    def value(self, address: obj.ObjectAddress) -> Any:
        """An object's current value, decoded (for tests and the status endpoint)."""
        with self._lock:
            self._advance_realtime()
            return self._read(address)

    def _apply_link_faults(self) -> None:
        faults = LinkFaults()
        if SimFault.DROP_FRAMES in self._faults:
            p = self._faults[SimFault.DROP_FRAMES]
            faults = replace(faults, drop_tx_probability=p, drop_rx_probability=p)
        if SimFault.DELAY_FRAMES in self._faults:
            faults = replace(faults, tx_delay_s=self._faults[SimFault.DELAY_FRAMES])
        if SimFault.BUS_SILENCE in self._faults:
            faults = replace(faults, silent=True)
        self.network.faults = faults
