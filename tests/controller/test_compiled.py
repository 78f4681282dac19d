"""The compiled hot path (controller/compiled.py) computes what the pure one does, bit for bit.

Each path runs in a process of its own (the choice is made when `controller` is first imported), on
the stored lockstep references of tests/controller/sim/test_lockstep_regression.py: the chain, the
supervisor-free lockstep rig and the simulator's physics over three closed-loop runs.
"""

from __future__ import annotations

import importlib.machinery
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller import compiled
from controller.compiled import HOT_MODULES, CompiledBuildError

ROOT = Path(__file__).resolve().parents[2]

_RECORD = """
import sys
import numpy as np
from controller import compiled
from tests.controller.sim import test_lockstep_regression as regression
plant, _ = regression._load()
arrays = regression.record(plant)
files = {m: sys.modules[m].__file__ for m in compiled.HOT_MODULES if m in sys.modules}
np.savez(sys.argv[1], **arrays)
print(compiled.active())
import json; print(json.dumps(files))
"""


def _run(out: Path, choice: str) -> tuple[bool, dict[str, str]]:
    env = {**os.environ, compiled.ENV: choice}
    result = subprocess.run(
        [sys.executable, "-c", _RECORD, str(out)], cwd=ROOT, env=env, capture_output=True, text=True,
        timeout=240, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    active, files = result.stdout.strip().splitlines()[-2:]
    return active == "True", json.loads(files)


def test_compiled_and_pure_paths_agree_bit_for_bit_on_the_lockstep_references(tmp_path: Path) -> None:
    pure_active, pure_files = _run(tmp_path / "pure.npz", "0")
    compiled_active, compiled_files = _run(tmp_path / "compiled.npz", "1")
    assert (pure_active, compiled_active) == (False, True)
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    # The runs imported the physics and the chain's modules, each from the path asked for.
    assert {"controller.control.chain", "controller.plant.orthosis", "controller.control.statespace"} <= set(
        compiled_files
    )
    assert all(f.endswith(suffix) for f in compiled_files.values()), compiled_files
    assert all(f.endswith(".py") for f in pure_files.values()), pure_files
    with np.load(tmp_path / "pure.npz") as pure, np.load(tmp_path / "compiled.npz") as comp:
        assert sorted(pure.files) == sorted(comp.files)
        assert len(pure.files) > 100
        for name in pure.files:
            a, b = pure[name], comp[name]
            assert a.dtype == b.dtype == np.float64 and a.shape == b.shape, name
            assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), name  # every bit, NaN included


def _fake_build(build_dir: Path, root: Path) -> None:
    """A manifest as `build` writes it, for the sources under `root` (no compiler needed)."""
    build_dir.mkdir()
    manifest = {
        "abi": compiled._abi(),
        "modules": list(HOT_MODULES),
        "sources": compiled._digests(compiled._watched(root), root),
    }
    (build_dir / compiled.MANIFEST).write_text(json.dumps(manifest))


def test_an_edited_source_makes_the_build_stale(tmp_path: Path) -> None:
    root = tmp_path / "repo"
    (root / "controller").mkdir(parents=True)
    for module in {*HOT_MODULES, *compiled._watched(ROOT)}:
        dest = compiled._source(module, root)
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes(compiled._source(module, ROOT).read_bytes())
    build_dir = tmp_path / "build"
    assert "no compiled build" in (compiled.stale_reason(build_dir, root) or "")
    _fake_build(build_dir, root)
    assert compiled.stale_reason(build_dir, root) is None
    # A module the compiled ones import (typed against) counts as much as a compiled one.
    for edited in ("controller.plant.orthosis", "controller.modes"):
        path = compiled._source(edited, root)
        original = path.read_text()
        path.write_text(original + "\n# edited\n")
        assert edited in (compiled.stale_reason(build_dir, root) or "")
        path.write_text(original)
    assert compiled.stale_reason(build_dir, root) is None


@pytest.mark.parametrize("choice", ["yes", "2"])
def test_an_unknown_choice_is_refused(choice: str) -> None:
    code = "import controller"
    env = {**os.environ, compiled.ENV: choice}
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60,
        check=False,
    )  # fmt: skip
    assert result.returncode != 0
    assert CompiledBuildError.__name__ in result.stderr and f"{compiled.ENV}={choice!r}" in result.stderr
