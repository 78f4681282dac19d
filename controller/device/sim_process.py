"""`genu sim`: the simulated drive (GENU_DRIVE: EPOS 24/5 or CiA 402) on a loopback CAN bus, in real time.

One process holds a python-can-remote server (websocket on loopback) bridging to a channel of
Genu's in-process interface (direct_bus.py, given as `interface=`, not the deprecated `bustype=`;
each client's receive thread hands its frames to the drive), the SimulatedEpos on that channel,
and a control endpoint (pyzmq REP, msgpack) for trainee actions. Controllers connect
with interface="remote", channel="ws://HOST:PORT/"; the server admits only connections from sockets of
its own user (loopback_peer.py).

Control requests (msgpack maps) and replies:
    {"op": "status"}                                   -> {"ok": true, "status": {...}}
    {"op": "set_behaviour", "behaviour": "walker", "params": {"cycle_time_s": 2.2}} -> {"ok": true}
    {"op": "impose_motion", "motion": {"kind": "angle_chirp", "centre_rad": 0.5, ...}} -> {"ok": true}
        (the knee driven along a test motion, controller.plant.patient.motion_to_wire)
    {"op": "set_thigh_angle", "thigh_angle_rad": 1.5708}  -> {"ok": true}  (seated)
    {"op": "inject", "fault": "drop_frames", "value": 0.2} -> {"ok": true}  (value optional)
    {"op": "clear", "fault": "bus_silence" | null}     -> {"ok": true}
    anything refused                                   -> {"ok": false, "error": "...", "field": "..."}
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any, TypeVar

import can
import msgpack
import zmq
from can_remote.server import RemoteServer
from zmq.auth.thread import ThreadAuthenticator

from controller.contract.enums import SimFault
from controller.contract.motion import ImposedMotion, motion_from_wire
from controller.device.direct_bus import INTERFACE as DIRECT_INTERFACE
from controller.device.drive_profile import drive_profile
from controller.device.loopback_peer import peer_uid
from controller.device.sim_node import SimulatedEpos
from controller.device.sim_realtime import FrameDelivery
from controller.errors import CommandRejected, ConfigurationError, DeviceError
from controller.link.keys import load_keys
from controller.loop.realtime import RealtimeOptions, RealtimeSession
from controller.modes import PatientBehaviour
from controller.plant.interface import DrivePhysics
from controller.plant.patient import imposed_motion_patient
from controller.settings import DriveSettings, SimulatorSettings, load

logger = logging.getLogger(__name__)

E = TypeVar("E", SimFault, PatientBehaviour)

#: How often the control loop checks for shutdown while waiting for a request, ms.
_POLL_MS = 100


def default_physics(settings: SimulatorSettings) -> DrivePhysics:
    """The simulated orthosis with the configured spring, at the configured physics rate."""
    from controller.plant.orthosis import SimulatedOrthosis
    from controller.plant.parameters import default_parameters

    params = dataclasses.replace(
        default_parameters(settings.spring), physics_rate_hz=settings.physics_rate_hz
    )
    return SimulatedOrthosis(params)


def _physics_factory(spec: str | None) -> Callable[[SimulatorSettings], DrivePhysics]:
    if spec is None:
        return default_physics
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise ConfigurationError(f"--physics={spec!r} must be written module:callable")
    factory: Callable[[SimulatorSettings], DrivePhysics] = getattr(importlib.import_module(module_name), attr)
    return factory


def handle_control(sim: SimulatedEpos, request: Any) -> dict[str, Any]:
    """Answer one control request (see the module docstring)."""
    if not isinstance(request, dict):
        return {"ok": False, "error": "request must be a map with an 'op' field", "field": "op"}
    op = request.get("op")
    try:
        if op == "status":
            return {"ok": True, "status": sim.status().as_dict()}
        if op == "set_behaviour":
            params = request.get("params")
            if params is not None and not isinstance(params, dict):
                raise CommandRejected("params must be a map of parameter names to numbers", field="params")
            sim.set_patient_behaviour(_enum(PatientBehaviour, request.get("behaviour"), "behaviour"), params)
            return {"ok": True}
        if op == "impose_motion":
            sim.set_patient(imposed_motion_patient(_motion(request.get("motion"))))
            return {"ok": True}
        if op == "set_thigh_angle":
            angle = request.get("thigh_angle_rad")
            if isinstance(angle, bool) or not isinstance(angle, (int, float)):
                raise CommandRejected("thigh_angle_rad must be a number", field="thigh_angle_rad")
            sim.set_thigh_angle(float(angle))
            return {"ok": True}
        if op == "inject":
            value = request.get("value")
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise CommandRejected(f"value={value!r} must be a number", field="value")
            sim.inject(
                _enum(SimFault, request.get("fault"), "fault"), None if value is None else float(value)
            )
            return {"ok": True}
        if op == "clear":
            name = request.get("fault")
            sim.clear(None if name is None else _enum(SimFault, name, "fault"))
            return {"ok": True}
    except CommandRejected as exc:
        return {"ok": False, "error": exc.reason, "field": exc.field}
    return {
        "ok": False,
        "error": (
            f"unknown op {op!r}; one of status, set_behaviour, impose_motion, set_thigh_angle, "
            "inject, clear"
        ),
        "field": "op",
    }


def _motion(value: Any) -> ImposedMotion:
    if not isinstance(value, dict):
        raise CommandRejected("motion must be a map with a 'kind' field", field="motion")
    try:
        return motion_from_wire(value)
    except ConfigurationError as exc:
        raise CommandRejected(str(exc), field="motion") from None


def _enum(kind: type[E], value: Any, field: str) -> E:
    try:
        return kind(value)
    except ValueError as exc:
        allowed = ", ".join(member.value for member in kind)
        raise CommandRejected(f"{field}={value!r} is not one of {allowed}", field=field) from exc


def control_socket(
    context: zmq.Context[zmq.Socket[bytes]], endpoint: str
) -> tuple[zmq.Socket[bytes], ThreadAuthenticator]:
    """The trainee endpoint, bound: a CURVE server like the controller's link, so that only Genu's
    clients (controller/link/keys.py) select patients or inject faults. Stop the authenticator
    after closing the socket."""
    keys = load_keys()
    auth = keys.authenticator(context)
    socket = context.socket(zmq.REP)
    socket.setsockopt(zmq.LINGER, 0)
    keys.serve(socket)
    try:
        socket.bind(endpoint)
    except zmq.ZMQError as exc:
        socket.close()
        auth.stop()
        raise ConfigurationError(f"--control-endpoint={endpoint!r}: cannot bind ({exc})") from exc
    return socket, auth


def _serve_control(
    sim: SimulatedEpos,
    socket: zmq.Socket[bytes],
    stop: threading.Event,
    drive_thread: threading.Thread | None = None,
) -> None:
    """Answer the control endpoint until `stop`; stop with an error once `drive_thread` has ended."""
    while not stop.is_set():
        if drive_thread is not None and not drive_thread.is_alive():
            # The node no longer answers on the bus: a simulator that kept serving its status would
            # report a frozen drive as if it were running.
            raise DeviceError("the simulated drive's thread ended; genu sim stops (see the log)")
        if not socket.poll(_POLL_MS):
            continue
        raw = socket.recv()
        try:
            request = msgpack.unpackb(raw, raw=False)
        except ValueError as exc:  # msgpack's ExtraData, FormatError and StackError are ValueErrors
            reply: dict[str, Any] = {"ok": False, "error": f"not msgpack: {exc}", "field": None}
        else:
            reply = handle_control(sim, request)
        socket.send(msgpack.packb(reply))


#: Below the controller's loop (80) and CAN receive thread (75).
SIM_FIFO_PRIORITY = 70
#: The simulator's main thread (control endpoint): real-time too, below its drive threads.
SIM_CONTROL_FIFO_PRIORITY = 60


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="genu sim", description=__doc__.splitlines()[0] if __doc__ else "")
    parser.add_argument("--host", help="loopback address to listen on (GENU_SIM_HOST)")
    parser.add_argument("--port", type=int, help="websocket port of the CAN server (GENU_SIM_PORT)")
    parser.add_argument("--channel", help="name of the virtual CAN channel (GENU_SIM_CHANNEL)")
    parser.add_argument("--node-id", type=int, help="CANopen node id of the drive (GENU_SIM_NODE_ID)")
    parser.add_argument("--spring", type=int, help="spring 1, 2 or 3 (GENU_SIM_SPRING)")
    parser.add_argument("--control-endpoint", help="zmq REP endpoint; default tcp://HOST:PORT+1")
    parser.add_argument("--physics", help="module:callable(settings) -> DrivePhysics; default the orthosis")
    parser.add_argument(
        "--behaviour",
        choices=[b.value for b in PatientBehaviour],
        help="simulated patient at start (needs a physics with a patient); default the physics' own",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the fault injection randomness")
    parser.add_argument(
        "--test-only-present-as-real-drive",
        action="store_true",
        help="tests only: answer with the EDS identity a real drive has, not the simulator's own",
    )
    args = parser.parse_args(list(argv))
    overrides = {
        key: value
        for key, value in (
            ("host", args.host),
            ("port", args.port),
            ("channel", args.channel),
            ("node_id", args.node_id),
            ("spring", args.spring),
        )
        if value is not None
    }
    settings = load(SimulatorSettings, **overrides)
    endpoint = args.control_endpoint or settings.resolved_control_endpoint()
    if not endpoint.startswith(("tcp://127.", "tcp://localhost:", "ipc://", "inproc://")):
        raise ConfigurationError(f"--control-endpoint={endpoint!r}: the simulator listens on loopback only")
    physics = _physics_factory(args.physics)(settings)

    # The drive thread, the bus threads and the control endpoint share the GIL; a short switch interval
    # keeps a SYNC from waiting up to the default 5 ms behind a physics step.
    previous_interval = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous_int = signal.signal(signal.SIGINT, on_signal)
    previous_term = signal.signal(signal.SIGTERM, on_signal)
    try:
        behaviour = None if args.behaviour is None else PatientBehaviour(args.behaviour)
        return _run(
            settings, endpoint, physics, args.seed, stop, behaviour,
            present_as_real_drive=args.test_only_present_as_real_drive,
        )  # fmt: skip
    finally:
        signal.signal(signal.SIGINT, previous_int)
        signal.signal(signal.SIGTERM, previous_term)
        sys.setswitchinterval(previous_interval)


class _GuardedServer(RemoteServer):  # type: ignore[misc]  # python-can-remote has no annotations
    """The CAN server, admitting only connections from sockets of this process's own user
    (loopback_peer.py); a stranger's connection is closed before any of its bytes is read."""

    def verify_request(self, request: Any, client_address: Any) -> bool:
        local = request.getsockname()
        uid = peer_uid((client_address[0], client_address[1]), (local[0], local[1]))
        if uid == os.getuid():
            return True
        logger.warning("CAN server: refused %s:%s (socket of uid %s)", *client_address[:2], uid)
        return False


def _run(
    settings: SimulatorSettings,
    endpoint: str,
    physics: DrivePhysics,
    seed: int,
    stop: threading.Event,
    behaviour: PatientBehaviour | None,
    *,
    present_as_real_drive: bool = False,
) -> int:
    try:
        # Only this user's processes put frames on the bus (loopback_peer.py).
        server = _GuardedServer(
            settings.host, settings.port, interface=DIRECT_INTERFACE, channel=settings.channel
        )
    except OSError as exc:
        raise ConfigurationError(f"port={settings.port}: cannot listen on {settings.host} ({exc})") from exc
    # The listening socket queues connections from now on; they are served only once the server
    # thread has its priority, so every per-client thread it starts inherits it.
    serve = threading.Event()

    def serve_when_raised() -> None:
        serve.wait()
        server.serve_forever()

    server_thread = threading.Thread(target=serve_when_raised, name="can-remote", daemon=True)
    server_thread.start()
    context = zmq.Context()
    socket, auth = control_socket(context, endpoint)
    sim: SimulatedEpos | None = None
    drive_thread: threading.Thread | None = None
    try:
        sim = SimulatedEpos(
            # By name, as the server opens its clients' buses: a missing entry point fails here.
            can.Bus(interface=DIRECT_INTERFACE, channel=settings.channel),
            physics,
            node_id=settings.node_id,
            seed=seed,
            torque_sensor_node_id=settings.torque_sensor_node_id,
            profile=drive_profile(load(DriveSettings).drive),  # GENU_DRIVE
            present_as_real_drive=present_as_real_drive,
        )
        if behaviour is not None:
            try:
                sim.set_patient_behaviour(behaviour)
            except CommandRejected as exc:
                raise ConfigurationError(f"--behaviour={behaviour.value}: {exc.reason}") from exc
        sim.start(FrameDelivery.SENDER_THREAD)  # each client's receive thread hands its frames over
        drive_thread = threading.Thread(target=sim.run_realtime, args=(stop,), name="sim-epos", daemon=True)
        drive_thread.start()
        # A real EPOS is dedicated real-time hardware. Where permitted, every Python thread of the
        # simulated drive runs SCHED_FIFO (below the controller's loop and CAN thread): the drive
        # thread (the drive's clock), the CAN server (its per-client threads inherit it; they hand
        # the frames to the drive) and, a step lower, this main thread serving the control endpoint. A thread
        # left at normal priority is preempted by ordinary load (a browser) while it holds the GIL
        # and stalls the others for tens of ms: the drive then misses the controller's heartbeat (EMCY 0x8130)
        # although the controller sent it on time. Nothing is started from this process later, so
        # no child inherits the priority.
        priority = RealtimeSession(
            RealtimeOptions(
                manage_gc=False,
                freeze_heap=True,  # a full collection of the whole heap stalled the drive 18-29 ms
                fifo_priority=SIM_CONTROL_FIFO_PRIORITY,
                companion_fifo_priority=SIM_FIFO_PRIORITY,
            ),
            [drive_thread, server_thread] + ([auth.thread] if auth.thread is not None else []),
        )
        priority.enter()
        serve.set()
        print(
            f"genu sim: ready on ws://{settings.host}:{settings.port}/ channel {settings.channel!r} "
            f"node {settings.node_id}; control {endpoint}",
            flush=True,
        )
        _serve_control(sim, socket, stop, drive_thread)
    finally:
        stop.set()
        serve.set()  # shutdown() waits for serve_forever to run and return
        if drive_thread is not None:
            drive_thread.join(timeout=2.0)
        socket.close()
        auth.stop()
        context.term()
        server.shutdown()
        server.server_close()
        if sim is not None:
            sim.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
