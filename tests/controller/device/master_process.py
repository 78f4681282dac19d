"""A controller stand-in for the cross-process tests: boot the drive, enable it, run at 200 Hz until killed.

Usage: python master_process.py ws://127.0.0.1:PORT/ RPM
"""

from __future__ import annotations

import sys
import time

from controller.device.cia402 import DriveState
from controller.device.drive_io import DriveCommand
from controller.device.epos_master import EposMaster
from controller.settings import CanSettings


def main() -> int:
    channel, rpm = sys.argv[1], int(sys.argv[2])
    master = EposMaster(CanSettings(interface="remote", channel=channel))
    master.open()
    master.boot()
    master.drive_to(DriveState.OPERATION_ENABLED)
    next_tick = time.monotonic()
    ticks = 0
    while True:
        master.sync()
        master.step(DriveState.OPERATION_ENABLED)
        master.write_command(DriveCommand(master.controlword, rpm))
        ticks += 1
        if ticks == 100:
            print("running", flush=True)
        next_tick += 0.005
        time.sleep(max(0.0, next_tick - time.monotonic()))


if __name__ == "__main__":
    sys.exit(main())
