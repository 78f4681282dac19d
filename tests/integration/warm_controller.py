"""`genu controller` started ahead of time: its modules imported, `main()` run on a line on stdin.

Restarting the controller twenty times in a test spends most of its time importing; a warm process
waits with everything imported while the previous controller still runs, so that after a kill the
new one only boots the drive. What runs is the unchanged `controller.app:main`, as `genu controller`.

    python -m tests.integration.warm_controller     (then write one line to its stdin)
"""

from __future__ import annotations

import sys

import controller.app  # the heavy imports (scipy, control, canopen, zmq) happen here

if __name__ == "__main__":
    if not sys.stdin.readline():
        sys.exit(0)  # stdin closed without a go: the test did not need this one
    sys.exit(controller.app.main([]))
