"""Every Python thread of the controller process is offered real-time priority with the loop."""

from __future__ import annotations

import threading
import uuid

from controller.app import controller_threads
from controller.device.epos_master import EposMaster
from controller.link.endpoints import LinkEndpoints
from controller.link.server import LinkServer
from controller.loop import notifier_threads
from controller.processes import free_ports
from controller.settings import CanSettings


def test_controller_threads_are_all_the_threads_besides_the_loop() -> None:
    """A thread left at normal priority, preempted by other load while it holds the GIL, stalls the
    loop and so the heartbeat the drive watches: none may be missed, the master's and link's included."""
    before = set(threading.enumerate())
    channel = f"genu-threads-{uuid.uuid4().hex}"
    master = EposMaster(CanSettings(interface="virtual", channel=channel))
    master.open()
    link = LinkServer(LinkEndpoints(*(f"tcp://127.0.0.1:{p}" for p in free_ports(3))))
    try:
        started = set(threading.enumerate()) - before
        offered = controller_threads()
        assert started and started <= set(offered)
        assert {*link.threads, *notifier_threads(master.network.notifier)} <= set(offered)
        assert threading.current_thread() not in offered
        assert all(thread.is_alive() for thread in offered)
    finally:
        link.close()
        master.close()
