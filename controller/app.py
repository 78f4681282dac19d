"""`genu controller`: the real-time process that owns one orthosis.

Start-up is safe by construction: the drive is reset, configured and verified by SDO (read back)
before PDO exchange starts; the supervisor stays INHIBITED until that is done and a spring
calibration is loaded; nothing moves until a clinician enables over the link.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import FrameType

from controller.control.chain import ControlChain
from controller.control.sensing import SpringCalibration, TorqueSensing
from controller.control.torque import make_torque_controller
from controller.device.bus_log import BusLog, BusLogFormat, SessionBusLog, bus_log_path
from controller.device.drive_profile import drive_profile
from controller.device.epos_master import DriveConfiguration, EposMaster
from controller.device.identity import read_identity
from controller.device.torque_sensor import TorqueSensorReader
from controller.errors import CalibrationError, DeviceError, GenuError
from controller.identify.calibration_store import load_calibration
from controller.link.server import LinkServer
from controller.loop.deadline import DeadlineLoop
from controller.loop.realtime import RealtimeOptions
from controller.runtime import ControllerRuntime
from controller.safety.drive_protection import CONTROLLER_HEARTBEAT_SIZING_MS, drive_protection_parameters
from controller.safety.faults import REACTIONS, FaultCode, FaultReaction
from controller.safety.limits import SafetyLimits
from controller.safety.supervisor import SafetySupervisor
from controller.settings import CanSettings, ControllerSettings, DriveSettings, load

log = logging.getLogger("genu.controller")

#: EPOS 24/5 continuous output current rating, mA.
EPOS_CONTINUOUS_CURRENT_MA = 5000


@dataclass(frozen=True)
class LoadedCalibration:
    calibration: SpringCalibration | None
    message: str


def load_spring_calibration(settings: ControllerSettings) -> LoadedCalibration:
    try:
        cal = load_calibration(settings.calibration_dir, settings.spring)
    except CalibrationError as exc:
        return LoadedCalibration(None, str(exc))
    where = settings.calibration_dir
    return LoadedCalibration(cal, f"spring {settings.spring} calibration loaded from {where}")


def drive_configuration(settings: ControllerSettings, limits: SafetyLimits) -> DriveConfiguration:
    """The drive's own protections, derived from the controller's limits (second safety layer)."""
    # The drive's consumer window is three 20 ms periods (60 ms) while the master sends its heartbeat
    # every 10 ms from its SCHED_FIFO loop: six chances per window. A dead controller leaves the motor
    # without current after the window plus the quick-stop ramp (a few ms from the low motor speeds
    # of a held or assisted knee, 57 ms at most from the velocity limit).
    protection = drive_protection_parameters(
        limits, controller_heartbeat_period_ms=CONTROLLER_HEARTBEAT_SIZING_MS
    )
    return DriveConfiguration(
        loop_period_s=1.0 / settings.loop_rate_hz,
        max_velocity_rpm=protection.max_velocity_rpm,
        # The EPOS 24/5 rates 5 A continuous; the output limit carries the torque-limit equivalent.
        continuous_current_limit_ma=min(protection.current_limit_ma, EPOS_CONTINUOUS_CURRENT_MA),
        output_current_limit_ma=protection.current_limit_ma,
        max_following_error_counts=protection.max_following_error,
        controller_heartbeat_ms=10,
        consumer_heartbeat_ms=protection.heartbeat_consumer_ms,
    )


def start_bus_log(settings: ControllerSettings, can_settings: CanSettings) -> BusLog | None:
    """The run's CAN log (GENU_BUS_LOG_DIR), started before the boot so that it holds the boot's SDO;
    its `sessions` writes each session's frames to a file of their own beside it."""
    if settings.bus_log_dir is None:
        return None
    fmt = BusLogFormat(settings.bus_log_format)
    bus_log = BusLog(
        can_settings,
        bus_log_path(settings.bus_log_dir, time.time(), fmt),
        sessions=SessionBusLog(settings.bus_log_dir, fmt),
    )
    bus_log.start()
    return bus_log


def build_runtime(
    settings: ControllerSettings,
    master: EposMaster,
    link: LinkServer,
    calibration: LoadedCalibration,
    *,
    reference_torque: Callable[[], float] | None = None,
    reactions: Mapping[FaultCode, FaultReaction] = REACTIONS,
) -> ControllerRuntime:
    dt_s = 1.0 / settings.loop_rate_hz
    # Without a stored calibration the torque estimate uses the published stiffness of the fitted
    # spring (CEP 2015 Table 2); the supervisor keeps the device INHIBITED until one is loaded.
    spring_cal = calibration.calibration or SpringCalibration.published(settings.spring)
    chain = ControlChain(
        TorqueSensing(spring_cal, settings.loop_rate_hz),
        make_torque_controller(settings.torque_controller, dt_s, spring_number=settings.spring),
    )
    supervisor = SafetySupervisor(SafetyLimits.from_settings(settings), reactions=reactions)
    return ControllerRuntime(
        settings,
        master,
        chain,
        supervisor,
        link,
        calibration_loaded=calibration.calibration is not None,
        reference_torque=reference_torque,
    )


def connect_and_boot(master: EposMaster, attempts: int, wait_s: float) -> None:
    """Connect and boot with retries: the drive (or the simulator) may come up after the controller."""
    connected = False
    for attempt in range(1, attempts + 1):
        try:
            if not connected:
                master.open()
                connected = True
            master.boot()
            return
        except DeviceError as exc:
            if attempt == attempts:
                raise
            log.warning("drive not ready (%s); retrying in %.1f s", exc, wait_s)
            time.sleep(wait_s)


def controller_threads() -> list[threading.Thread]:
    """Every other live Python thread of the controller, to run SCHED_FIFO one step below the loop.

    Call it from the loop's thread just before the loop starts. That is the CAN receive thread,
    because the tick needs its TPDOs (raising the loop alone delays them: bench/bench_loop.py), the
    link's threads (estop listener; commands and telemetry) and any worker
    started before the loop (the design checks of the other torque controllers). None may stay at
    normal priority: such a thread, preempted by ordinary load (a browser) while it holds the GIL,
    stalls the loop for tens of ms, and with it the heartbeat the drive's consumer watches
    (docs/safety.md). Threads the loop thread starts inherit its priority.
    """
    me = threading.current_thread()
    return [thread for thread in threading.enumerate() if thread is not me and thread.is_alive()]


def open_torque_sensor(settings: ControllerSettings, master: EposMaster) -> Callable[[], float] | None:
    """The reference torque sensor's reading, when one is configured and answers; else None (the
    spring calibration is then refused with that reason, everything else runs)."""
    if not settings.torque_sensor_node_id:
        return None
    try:
        sensor = TorqueSensorReader(
            master.network, settings.torque_sensor_node_id, scale_nm=settings.torque_sensor_scale_nm
        )
        sensor.open()
    except GenuError as exc:
        log.error("torque sensor not used: %s", exc)
        return None
    log.info("reference torque sensor on node %d", settings.torque_sensor_node_id)
    return sensor.torque_nm


def main(
    argv: Sequence[str] | None = None, *, reactions: Mapping[FaultCode, FaultReaction] = REACTIONS
) -> int:
    """`genu controller`. `reactions` is the fault reaction table: the chosen one (faults.REACTIONS)
    unless a bench measures another (bench/stop_reaction_controller.py); no setting changes it."""
    parser = argparse.ArgumentParser(prog="genu controller", description=__doc__.splitlines()[0])
    parser.add_argument("--boot-attempts", type=int, default=30)
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(list(argv) if argv is not None else None)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    logging.getLogger("canopen").setLevel(logging.WARNING)  # its INFO lines narrate every SDO

    settings = load(ControllerSettings)
    can_settings = load(CanSettings)
    limits = SafetyLimits.from_settings(settings)
    calibration = load_spring_calibration(settings)
    log.info(calibration.message)

    profile = drive_profile(load(DriveSettings).drive)
    master = EposMaster(can_settings, drive_configuration(settings, limits), profile=profile)
    bus_log = start_bus_log(settings, can_settings)
    try:
        connect_and_boot(master, args.boot_attempts, 1.0)
    except DeviceError as exc:
        log.error("drive could not be configured, it stays disabled: %s", exc)
        master.close()
        if bus_log is not None:
            bus_log.stop()
        return 1
    where = f"{can_settings.interface} {can_settings.channel}"
    log.info("drive (%s) configured and verified on %s", profile.kind.value, where)
    try:
        identity = read_identity(master.node)
    except DeviceError as exc:
        log.error("drive identity could not be read, it stays disabled: %s", exc)
        master.close()
        if bus_log is not None:
            bus_log.stop()
        return 1
    log.info("drive identity: %s (%s)", identity, identity.kind.value)

    link = LinkServer.from_settings(settings)
    runtime = build_runtime(
        settings,
        master,
        link,
        calibration,
        reference_torque=open_torque_sensor(settings, master),
        reactions=reactions,
    )
    runtime.identity = identity.as_status()
    runtime.session_bus_log = bus_log.sessions if bus_log is not None else None
    link.on_estop = runtime.emergency_stop
    loop = DeadlineLoop(
        settings.loop_rate_hz,
        realtime=RealtimeOptions.for_controller(),
        companions=controller_threads(),
    )

    def _stop(signum: int, frame: FrameType | None) -> None:
        del signum, frame
        loop.stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)

    log.info("control loop at %.0f Hz; link on %s", settings.loop_rate_hz, link.endpoints.command)
    try:
        loop.run(runtime.tick)
    finally:
        runtime.shutdown()
        link.close()
        master.close()
        if bus_log is not None:
            bus_log.stop()
    stats = loop.stats()
    log.info("loop ended: %d ticks, %d overruns", stats.ticks, stats.overruns)
    return 0


if __name__ == "__main__":
    sys.exit(main())
