"""SET_TORQUE_CONTROLLER on the running controller: the controllers of every kind are built before
the loop starts, and a switch reuses them. Building one inside the tick stalled the loop long enough
for the drive's heartbeat consumer to stop it (EMCY 0x8130) when a session started."""

from __future__ import annotations

from controller.link.messages import CommandKind
from controller.modes import TorqueControllerKind
from tests.controller.safety.test_enable_design_gate import rig


def test_switching_reuses_the_controllers_prepared_before_the_loop_started() -> None:
    with rig(200.0) as r:
        seen: dict[TorqueControllerKind, list[int]] = {kind: [] for kind in TorqueControllerKind}
        for _round in range(3):
            for kind in TorqueControllerKind:
                reply = r.command(CommandKind.SET_TORQUE_CONTROLLER, {"kind": kind.value})
                assert reply.ok, reply.reason
                assert reply.data["torque_controller"] == kind.value
                # The design check's verdict is ready at once: nothing is computed for the switch.
                assert reply.data["design_check"]["state"] != "running", reply.data["design_check"]
                controller = r.runtime.chain.torque_controller
                assert controller.kind is kind
                seen[kind].append(id(controller))
        for kind, ids in seen.items():
            assert len(set(ids)) == 1, f"{kind.value}: a new controller was built on a switch"

