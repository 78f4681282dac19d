"""ENABLE is gated by the controller design check (issue 4), in-process on the real parts.

Each test runs the controller runtime against the simulated EPOS node (SimulatedOrthosis physics) on a
python-can virtual bus through the EposMaster (boot, SDO configuration, SYNC and PDOs), with a real
LinkServer on loopback, ticked by the DeadlineLoop in its own thread; commands arrive through a
LinkClient, as from the backend. The probe finding of the modelling notes is shown
on the gate: the published K(s) of ICAR eq. 14, in its physical units (rad/s -> rpm), on the ideal
CEP 2015 eq. 14 plant with one sample of delay, is unstable at 200 Hz and stable at 1 kHz, so the
controller refuses to enable at 200 Hz and enables at 1 kHz.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import can
import pytest

from controller.control.chain import ControlChain
from controller.control.sensing import SpringCalibration, TorqueSensing
from controller.control.torque import (
    HinfTorqueController,
    TorqueController,
    VelocityCommandScaling,
    make_torque_controller,
)
from controller.device.epos_master import EposMaster
from controller.device.sim_node import SimulatedEpos
from controller.link.client import LinkClient
from controller.link.endpoints import LinkEndpoints
from controller.link.messages import CommandKind, Reply
from controller.link.server import LinkServer
from controller.loop.deadline import DeadlineLoop
from controller.modes import TorqueControllerKind
from controller.plant.orthosis import SimulatedOrthosis
from controller.plant.parameters import default_parameters
from controller.processes import free_ports
from controller.runtime import ControllerRuntime
from controller.safety.design_gate import LoopModel
from controller.safety.drive_protection import drive_configuration
from controller.safety.limits import SafetyLimits
from controller.safety.supervisor import SafetySupervisor
from controller.settings import CanSettings, ControllerSettings

#: The runtime ticks on the real clock against a simulated drive thread: alone, after the others.
pytestmark = pytest.mark.serial

SPRING = 3


@dataclass
class Rig:
    runtime: ControllerRuntime
    client: LinkClient
    #: Faults that latched with nothing injected (a loaded machine missing 1 kHz deadlines), reset.
    spurious: list[str]

    def command(self, kind: CommandKind, args: dict[str, object] | None = None) -> Reply:
        reply = self.client.request(kind, dict(args or {}), timeout_s=5.0)
        assert reply.reason != "timeout", "the controller did not answer"
        return reply

    def enable(self) -> Reply:
        """ENABLE. A refusal that is not the design gate's (a fault latched with nothing injected, e.g.
        loop overruns or the drive's heartbeat consumer on a loaded machine at 1 kHz) is counted,
        reset, and the enable retried."""
        for _ in range(6):
            status = self.command(CommandKind.STATUS).data
            if status["fault"] or status["drive_state"] in ("fault", "fault_reaction_active"):
                self.spurious.append(str(status["fault"] or status["drive_state"]))
                self.command(CommandKind.RESET_FAULT)
                time.sleep(0.1)
                continue
            reply = self.command(CommandKind.ENABLE)
            if reply.ok or reply.data.get("field") == "torque_controller":
                return reply
            self.spurious.append(reply.reason)
            time.sleep(0.1)
        raise AssertionError(f"faults latched with nothing injected: {self.spurious}")


@contextmanager
def rig(
    rate_hz: float,
    controller: TorqueController | None = None,
    loop_model: LoopModel | None = None,
) -> Iterator[Rig]:
    channel = f"genu-gate-{uuid.uuid4().hex}"
    settings = ControllerSettings(loop_rate_hz=rate_hz, spring=SPRING)
    limits = SafetyLimits.from_settings(settings)
    sim = SimulatedEpos(
        can.Bus(interface="virtual", channel=channel), SimulatedOrthosis(default_parameters(SPRING))
    )
    stop = threading.Event()
    sim.start()
    drive_thread = threading.Thread(target=sim.run_realtime, args=(stop,), daemon=True)
    drive_thread.start()
    master = EposMaster(
        CanSettings(interface="virtual", channel=channel), drive_configuration(settings, limits)
    )
    endpoints = LinkEndpoints(*(f"tcp://127.0.0.1:{port}" for port in free_ports(3)))
    link = LinkServer(endpoints)
    client = LinkClient(endpoints)
    loop = DeadlineLoop(rate_hz)
    loop_thread: threading.Thread | None = None
    try:
        master.open()
        master.boot()
        dt_s = 1.0 / rate_hz
        chain = ControlChain(
            TorqueSensing(SpringCalibration.published(SPRING), rate_hz),
            controller or make_torque_controller(TorqueControllerKind.HINF, dt_s, spring_number=SPRING),
        )
        runtime = ControllerRuntime(
            settings,
            master,
            chain,
            SafetySupervisor(limits),
            link,
            calibration_loaded=True,
            loop_model=loop_model,
        )
        loop_thread = threading.Thread(target=loop.run, args=(runtime.tick,), daemon=True)
        loop_thread.start()
        r = Rig(runtime, client, [])
        end = time.monotonic() + 5.0
        # Out of INHIBITED once the first feedback is in (READY, or a latched fault that enable() resets).
        while r.command(CommandKind.STATUS).data["safety_state"] == "inhibited":
            assert time.monotonic() < end, "the supervisor never left inhibited"
            time.sleep(0.02)
        # Motion commands need a session the backend opened (controller/session_gate.py).
        assert r.command(CommandKind.OPEN_SESSION, {"session": "rig", "account": "tests"}).ok
        yield r
        print(f"faults latched with nothing injected: {r.spurious}")
    finally:
        loop.stop()
        if loop_thread is not None:
            loop_thread.join(timeout=2.0)
        client.close()
        stop.set()
        drive_thread.join(timeout=2.0)
        link.close()
        master.close()
        sim.close()


#: The probe's loop: the eq. 14 plant with the drive's PI (CEP 2015 Table 3), one sample of delay,
#: the torque measured without the 50 Hz filter.
IDEAL = LoopModel.for_spring(SPRING, measurement_cutoff_hz=None)


def published_physical(rate_hz: float) -> HinfTorqueController:
    return HinfTorqueController(1.0 / rate_hz, scaling=VelocityCommandScaling.PHYSICAL)


def test_published_k_on_the_ideal_plant_is_refused_at_200_hz_with_the_reason() -> None:
    with rig(200.0, published_physical(200.0), IDEAL) as r:
        status = r.command(CommandKind.STATUS).data["design_check"]
        reply = r.enable()
        print(f"200 Hz, published K(s), ideal plant: {reply.reason}")
        assert not reply.ok and reply.data["field"] == "torque_controller"
        assert "unstable at 200 Hz with 1 sample(s) of delay" in reply.reason
        assert status["state"] == "failed" and status["stable"] is False
        assert status["spectral_radius"] > 1.0
        time.sleep(0.1)
        assert r.command(CommandKind.STATUS).data["safety_state"] == "ready"  # nothing moved


def test_published_k_on_the_ideal_plant_enables_at_1_khz_with_its_margins() -> None:
    with rig(1000.0, published_physical(1000.0), IDEAL) as r:
        reply = r.enable()
        assert reply.ok, reply.reason
        check = reply.data["design_check"]
        print(f"1 kHz, published K(s), ideal plant: {check['reason']}")
        assert check["state"] == "passed" and check["stable"] is True
        assert check["gain_margin_db"] >= 6.0 and check["phase_margin_deg"] >= 30.0
        assert reply.data["safety_state"] in ("ready", "ramping_up")  # the enable takes effect next tick


def test_the_default_configuration_enables_and_reports_its_margins() -> None:
    with rig(200.0) as r:
        status = r.command(CommandKind.STATUS).data["design_check"]
        assert status["state"] == "passed", status
        assert status["controller"] == "hinf" and status["delay_samples"] == 1
        assert status["min_gain_margin_db"] == 6.0 and status["min_phase_margin_deg"] == 30.0
        reply = r.enable()
        assert reply.ok, reply.reason
        print(f"default 200 Hz: {status['reason']}")


def test_a_margin_below_its_limit_is_named_in_the_refusal() -> None:
    strict = LoopModel.for_spring(SPRING, min_gain_margin_db=40.0)
    with rig(200.0, loop_model=strict) as r:
        reply = r.enable()
        assert not reply.ok
        assert "gain margin" in reply.reason and "below the minimum 40.0 dB" in reply.reason


def test_switching_controllers_checks_the_new_one_before_enable() -> None:
    with rig(200.0) as r:
        assert r.runtime.design_gate.wait_idle(10.0)  # the other kinds, checked in the background
        for kind in TorqueControllerKind:
            reply = r.command(CommandKind.SET_TORQUE_CONTROLLER, {"kind": kind.value})
            assert reply.ok, reply.reason
            assert reply.data["design_check"]["controller"] == kind.value
            assert reply.data["design_check"]["state"] == "passed"
        assert r.enable().ok


@pytest.mark.parametrize("rate_hz", [200.0, 1000.0])
def test_an_unchecked_controller_is_never_enabled_while_its_check_runs(rate_hz: float) -> None:
    # A controller the gate has never seen: ENABLE is refused until its check is cached.
    with rig(rate_hz) as r:
        # Handed to the chain directly (no link command builds one): the gate has no verdict for it.
        r.runtime.chain.set_torque_controller(published_physical(rate_hz))
        first = r.enable()
        assert not first.ok and first.data["field"] == "torque_controller"
        assert r.runtime.design_gate.wait_idle(10.0)
        second = r.enable()
        # At 200 Hz the physical K is unstable even with the filter; at 1 kHz the filter tips it
        # over too (spectral radius 1.004): the default loop model includes the 50 Hz Butterworth.
        assert not second.ok and "unstable" in second.reason
