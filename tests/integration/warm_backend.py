"""`genu serve` from a zygote: its modules imported once, then one backend forked per line on stdin.

A backend start spends seconds importing (FastAPI, uvicorn, viser, scipy); a test that kills and
restarts the backend five times would spend most of its time there. The zygote imports, then for
each line it reads forks a child that runs the unchanged `genu serve ARGS` (controller.cli:main),
and writes the child's pid on stdout. The children write to the zygote's stderr (the test's log)
and are reaped by the zygote once killed.

    python -m tests.integration.warm_backend ARGS...
"""

from __future__ import annotations

import os
import signal
import sys

import uvicorn  # noqa: F401  (what `genu serve` imports once it runs)

import backend.app  # the heavy imports happen here, once
import backend.device_link
import backend.viser_scene  # noqa: F401
import controller.cli


def _serve(argv: list[str]) -> int:
    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    os.dup2(2, 1)  # the log, not the pid pipe
    return controller.cli.main(["serve", *argv])


if __name__ == "__main__":
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # killed children are reaped by the kernel
    while sys.stdin.readline():
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                code = _serve(sys.argv[1:])
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        os.write(1, f"{pid}\n".encode())
