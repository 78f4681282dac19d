"""`genu`: one entry point for every Genu process and tool.

Each subcommand lives in its own module, imported only when it runs, so that the controller process
never imports the backend and the other way round.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Sequence

from controller.errors import ConfigurationError

#: subcommand -> ("module:function", one-line help). The function takes argv and returns an exit code.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("launcher.demo:main", "run the whole system on the simulated device"),
    "controller": ("controller.app:main", "run the controller process for one orthosis"),
    "sim": ("controller.device.sim_process:main", "run the simulated EPOS node on a loopback CAN bus"),
    "doctor": ("controller.device.doctor:main", "probe a drive read-only before its first enable"),
    "serve": ("backend.serve:main", "run the backend (API, console, recorder, 3D view)"),
    "admin": ("backend.admin_cli:main", "manage accounts and verify the audit log"),
    "characterize": ("controller.identify.cli:main", "run a characterization procedure"),
    "reproduce": ("controller.identify.reproduce:main", "reproduce the papers' experiments on the simulator"),
    "fit-plant": ("controller.identify.plant_fit:main", "fit the drive's parameters to the papers' figures"),
    "bus-log": ("controller.identify.bus_log_cli:main", "replay a session's CAN bus log into the analysis"),
    "bench": ("bench.cli:main", "run benchmarks and print figures beside their anchors"),
}


def _usage() -> str:
    width = max(len(name) for name in SUBCOMMANDS)
    lines = ["usage: genu <command> [options]", "", "commands:"]
    lines += [f"  {name.ljust(width)}  {help_}" for name, (_, help_) in SUBCOMMANDS.items()]
    return "\n".join(lines)


def _resolve(target: str) -> Callable[[Sequence[str]], int]:
    module_name, func_name = target.split(":")
    module = importlib.import_module(module_name)
    func: Callable[[Sequence[str]], int] = getattr(module, func_name)
    return func


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in {"-h", "--help", "help"}:
        print(_usage())
        return 0
    name, rest = args[0], args[1:]
    if name not in SUBCOMMANDS:
        print(f"genu: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    try:
        return _resolve(SUBCOMMANDS[name][0])(rest)
    except ConfigurationError as exc:
        print(f"genu {name}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
