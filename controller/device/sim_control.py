"""`SimControlClient`: the trainee actions of a running `genu sim`, over its control endpoint.

One REQ socket per call (a lost reply cannot wedge the next request). Refusals come back as
CommandRejected naming the field; a simulator that does not answer raises DriveTimeout.
"""

from __future__ import annotations

from typing import Any

import msgpack
import zmq

from controller.contract.enums import PatientBehaviour, SimFault
from controller.contract.errors import CommandRejected, ConfigurationError, DriveTimeout
from controller.contract.motion import ImposedMotion, motion_to_wire
from controller.link.keys import LinkKeys, load_keys


class SimControlClient:
    """A client of the simulator's control endpoint, with Genu's link keys (controller/link/keys.py)."""

    def __init__(self, endpoint: str, *, timeout_s: float = 1.0, keys: LinkKeys | None = None) -> None:
        if not endpoint.startswith(("tcp://127.", "tcp://localhost:", "ipc://", "inproc://")):
            raise ConfigurationError(f"endpoint={endpoint!r}: the simulator listens on loopback only")
        if not 0.0 < timeout_s <= 10.0:
            raise ConfigurationError(f"timeout_s={timeout_s} must lie in (0, 10] s")
        self.endpoint = endpoint
        self._keys = keys if keys is not None else load_keys()
        self._timeout_ms = round(timeout_s * 1000.0)

    def status(self) -> dict[str, Any]:
        status: dict[str, Any] = self._call({"op": "status"})["status"]
        return status

    def set_behaviour(self, behaviour: PatientBehaviour, params: dict[str, float] | None = None) -> None:
        """Select the simulated patient; `params` names fields of its parameters dataclass."""
        request: dict[str, object] = {"op": "set_behaviour", "behaviour": PatientBehaviour(behaviour).value}
        if params:
            request["params"] = dict(params)
        self._call(request)

    def impose_motion(self, motion: ImposedMotion) -> None:
        """Drive the knee along a test motion (CEP 2015 sec. 4.4, Kong 2009 sec. V-B): the simulated
        patient becomes a stiff drive that takes the knee to the motion's start and follows it."""
        self._call({"op": "impose_motion", "motion": motion_to_wire(motion)})

    def set_thigh_angle(self, thigh_angle_rad: float) -> None:
        """The patient's posture: 0 standing, pi/2 seated (thigh horizontal)."""
        self._call({"op": "set_thigh_angle", "thigh_angle_rad": float(thigh_angle_rad)})

    def inject(self, fault: SimFault, value: float | None = None) -> None:
        request: dict[str, Any] = {"op": "inject", "fault": SimFault(fault).value}
        if value is not None:
            request["value"] = value
        self._call(request)

    def clear(self, fault: SimFault | None = None) -> None:
        self._call({"op": "clear", "fault": None if fault is None else SimFault(fault).value})

    def _call(self, request: dict[str, Any]) -> dict[str, Any]:
        context: Any = zmq.Context.instance()
        sock = context.socket(zmq.REQ)
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.RCVTIMEO, self._timeout_ms)
        sock.setsockopt(zmq.SNDTIMEO, self._timeout_ms)
        self._keys.connect(sock)
        try:
            sock.connect(self.endpoint)
            sock.send(msgpack.packb(request))
            reply: dict[str, Any] = msgpack.unpackb(sock.recv(), raw=False)
        except zmq.Again as exc:
            raise DriveTimeout(f"the simulator at {self.endpoint} did not answer {request['op']!r}") from exc
        finally:
            sock.close()
        if not reply.get("ok"):
            raise CommandRejected(str(reply.get("error")), field=reply.get("field"))
        return reply
