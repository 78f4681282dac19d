"""`genu controller` started ahead of time: its modules imported, `main()` run on a line on stdin.

A controller start spends most of its time importing; a warm process imports while something else
runs (the simulator starting, or the previous controller before a kill), so that on the go it only
boots the drive. What runs is the unchanged `genu controller` (controller.cli:main).

    python -m tests.integration.warm_controller     (then write one line to its stdin)
"""

from __future__ import annotations

import sys

import controller.app  # the heavy imports: scipy, control, canopen, zmq
import controller.cli

if __name__ == "__main__":
    if not sys.stdin.readline():
        sys.exit(0)  # stdin closed without a go: the test did not need this one
    sys.exit(controller.cli.main(["controller"]))
