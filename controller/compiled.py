"""The compiled hot path: the tick's modules and the simulator's physics, built ahead of time by mypyc.

`./scripts/setup` runs `main(["build"])`, which compiles `HOT_MODULES` from a copy
of the sources into `<venv>/genu-compiled/` (never beside the sources, so the editable install and
the pure modules stay as they are) and writes a manifest of the sources it compiled. Importing
`controller` calls `install()`, which puts a finder ahead of the others that loads the compiled
copies of exactly those modules, all or none (a compiled module calls its compiled neighbours
directly, so a mixture would hold two versions of a class). Which path runs, by GENU_COMPILED:

- unset: compiled when the build matches the sources, otherwise the pure modules, with a warning
  when a build exists but is stale (an edited module never runs stale; `./scripts/setup` rebuilds);
- `0`: the pure modules (a debugger, coverage or a profiler sees their Python frames);
- `1`: compiled, and `CompiledBuildError` when the build is missing or stale.

Same code either way: mypyc compiles the typed Python as it is (same float operations in the same
order; tests/controller/test_compiled.py compares both paths on the stored lockstep references).
"""

from __future__ import annotations

import ast
import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import logging
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

log = logging.getLogger("genu.compiled")

#: The modules compiled: the control chain and its parts, the supervisor, the drive records and units,
#: the runtime's tick (controller/runtime.py; its command handler, runtime_commands.py, stays pure),
#: the tick's CAN frame encoder (frame_burst.py), and the simulator's physics (controller/plant/).
#: Pure: records.builder (it builds code at run time), the parsers of a console's input into typed
#: records, schedule.py and torque_signals.py, and the EPOS master (compiled code trusts a record's
#: annotations and would refuse a wrong type with a TypeError naming no field, before the record's
#: own check names it).
HOT_MODULES: tuple[str, ...] = (
    "controller.control.chain",
    "controller.control.engagement",
    "controller.control.sensing",
    "controller.control.statespace",
    "controller.control.filters",
    "controller.control.gait_phase",
    "controller.control.gait_reference",
    "controller.control.impedance",
    "controller.control.torque",
    "controller.safety.supervisor",
    "controller.safety.checks",
    "controller.safety.conditions",
    "controller.safety.encoder_watch",
    "controller.safety.tick_io",
    "controller.safety.clamps",
    "controller.safety.compliant_stop",
    "controller.safety.limits",
    "controller.safety.faults",
    "controller.safety.states",
    "controller.device.drive_io",
    "controller.control.drive_units",
    "controller.runtime",
    "controller.device.frame_burst",
    "controller.plant.orthosis",
    "controller.plant.sea",
    "controller.plant.leg",
    "controller.plant.encoders",
    "controller.plant.epos_velocity_loop",
    "controller.plant.patient",
    "controller.plant.fatigue",
)
#: mypyc's shared library of the group (a top-level module beside the compiled package tree).
GROUP = "genu_hot"
ENV = "GENU_COMPILED"
ROOT = Path(__file__).resolve().parents[1]
BUILD_DIR = Path(sys.prefix) / "genu-compiled"
MANIFEST = "manifest.json"


class CompiledBuildError(ImportError):
    """GENU_COMPILED=1 but the compiled build is missing or does not match the sources."""


@dataclass(frozen=True)
class _State:
    active: bool
    reason: str


_state = _State(False, "not installed")


def _source(module: str, root: Path = ROOT) -> Path:
    return root.joinpath(*module.split(".")).with_suffix(".py")


def _watched(root: Path = ROOT) -> list[str]:
    """The compiled modules and the controller modules they import (whose classes they were typed
    against): a change to any of them makes the build stale."""
    seen = set(HOT_MODULES)
    for module in HOT_MODULES:
        tree = ast.parse(_source(module, root).read_text())
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.ImportFrom)
                and node.module
                and node.module.startswith("controller")
                and _source(node.module, root).is_file()
            ):
                seen.add(node.module)
    return sorted(seen)


def _digests(modules: Sequence[str], root: Path = ROOT) -> dict[str, str]:
    return {m: hashlib.sha256(_source(m, root).read_bytes()).hexdigest() for m in modules}


def _abi() -> str:
    return f"{sys.implementation.cache_tag}-{sys.abiflags}-{importlib.machinery.EXTENSION_SUFFIXES[0]}"


def _read_manifest(build_dir: Path) -> dict[str, object] | None:
    try:
        data = json.loads((build_dir / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def stale_reason(build_dir: Path = BUILD_DIR, root: Path = ROOT) -> str | None:
    """Why the build cannot be used with these sources, or None when it matches them."""
    manifest = _read_manifest(build_dir)
    if manifest is None:
        return f"no compiled build in {build_dir} (./scripts/setup builds it)"
    if manifest.get("abi") != _abi():
        return f"the compiled build is for {manifest.get('abi')}, this interpreter is {_abi()}"
    if tuple(manifest.get("modules", ())) != HOT_MODULES:  # type: ignore[arg-type]
        return "the compiled build has another module list (./scripts/setup rebuilds it)"
    recorded = manifest.get("sources")
    if not isinstance(recorded, dict):
        return "the compiled build's manifest names no sources"
    try:
        now = _digests(list(recorded), root)
    except OSError as exc:
        return f"a compiled module's source is gone: {exc}"
    changed = sorted(m for m, digest in now.items() if recorded[m] != digest)
    if changed:
        return f"sources changed since the compiled build: {', '.join(changed)} (./scripts/setup rebuilds it)"
    return None


class _CompiledFinder(importlib.abc.MetaPathFinder):
    """Finds the compiled copy of each hot module (and the group library) in the build directory."""

    def __init__(self, build_dir: Path) -> None:
        src = build_dir / "src"
        suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
        self._paths = {m: str(src.joinpath(*m.split(".")).with_suffix("")) + suffix for m in HOT_MODULES}
        self._paths[f"{GROUP}__mypyc"] = str(src / f"{GROUP}__mypyc{suffix}")

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        so = self._paths.get(fullname)
        if so is None:
            return None
        loader = importlib.machinery.ExtensionFileLoader(fullname, so)
        return importlib.util.spec_from_file_location(fullname, so, loader=loader)


def install() -> bool:
    """Select the compiled or the pure modules (GENU_COMPILED, see the module docstring); True if compiled.

    Called by controller/__init__.py, before any hot module is imported."""
    global _state
    if any(isinstance(f, _CompiledFinder) for f in sys.meta_path):
        return _state.active
    choice = os.environ.get(ENV, "").strip()
    if choice not in ("", "0", "1"):
        raise CompiledBuildError(f"{ENV}={choice!r}: must be 0 (pure Python), 1 (compiled) or unset")
    if choice == "0":
        _state = _State(False, f"{ENV}=0")
        return False
    loaded = sorted(m for m in HOT_MODULES if m in sys.modules)
    reason = stale_reason() or (f"already imported as pure modules: {', '.join(loaded)}" if loaded else None)
    if reason is not None:
        if choice == "1":
            raise CompiledBuildError(f"{ENV}=1: {reason}")
        # A stale build is worth a warning; none at all is how an installed package (Docker) runs.
        level = logging.INFO if _read_manifest(BUILD_DIR) is None else logging.WARNING
        log.log(level, "running the pure-Python hot path: %s", reason)
        _state = _State(False, reason)
        return False
    sys.meta_path.insert(0, _CompiledFinder(BUILD_DIR))
    _state = _State(True, f"compiled by mypyc ({BUILD_DIR})")
    return True


def active() -> bool:
    """Whether the hot modules are the compiled ones."""
    return _state.active


def description() -> str:
    """Which hot path runs and why, for benchmarks and logs."""
    return ("compiled" if _state.active else "pure Python") + f": {_state.reason}"


def build(build_dir: Path = BUILD_DIR, root: Path = ROOT) -> bool:
    """Compile HOT_MODULES into `build_dir` unless it matches the sources already; True if it built.

    mypyc compiles a copy of the package (it writes its extension modules beside the sources it
    compiles, and needs the rest of the package to type-check them); the copy is kept, so that the
    manifest describes exactly what was compiled. The new build replaces the old one whole."""
    if stale_reason(build_dir, root) is None:
        return False
    work = build_dir.with_name(build_dir.name + ".new")
    shutil.rmtree(work, ignore_errors=True)
    src = work / "src"
    skip = shutil.ignore_patterns("__pycache__", "*.so")
    shutil.copytree(root / "controller", src / "controller", ignore=skip)
    shutil.copy2(root / "pyproject.toml", src / "pyproject.toml")
    watched = _watched(src)
    paths = [str(_source(m, Path("."))) for m in HOT_MODULES]
    jobs = max(1, len(os.sched_getaffinity(0)))
    script = (
        "from setuptools import setup\n"
        "from mypyc.build import mypycify\n"
        f"modules = mypycify({paths!r}, opt_level='3', multi_file=True, group_name={GROUP!r})\n"
        "setup(name='genu-hot', ext_modules=modules,\n"
        f"      script_args=['build_ext', '--inplace', '--parallel', '{jobs}'])\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], cwd=src, capture_output=True, text=True, check=False
    )
    if result.returncode != 0:
        raise CompiledBuildError(f"mypyc build failed:\n{result.stdout[-4000:]}\n{result.stderr[-4000:]}")
    manifest = {"abi": _abi(), "modules": list(HOT_MODULES), "sources": _digests(watched, src)}
    (work / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True))
    shutil.rmtree(src / "build", ignore_errors=True)  # mypyc's C sources and objects
    old = build_dir.with_name(build_dir.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if build_dir.exists():
        build_dir.rename(old)
    work.rename(build_dir)
    shutil.rmtree(old, ignore_errors=True)
    return True


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="controller.compiled", description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("build", "status"))
    args = parser.parse_args(argv)
    if args.action == "build":
        print("compiled the hot path" if build() else "the compiled hot path is up to date")
        return 0
    reason = stale_reason()
    print(f"build: {'current' if reason is None else reason}; this process: {description()}")
    return 0
