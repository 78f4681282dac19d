"""No source module over 500 lines: a longer one is split into modules named for what they do.

Exempt: tests/ (a test file follows the module it tests) and generated files, which nobody edits
by hand: frontend/src/api/schema.d.ts is openapi-typescript's output from frontend/openapi.json
(`npm run gen:api`), rewritten whole at each API change.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 500
#: Where the hand-written modules live: Python packages and scripts, the console's TypeScript.
SOURCE_DIRS = ("controller", "backend", "bench", "launcher", "scripts", "frontend/src", "frontend/scripts")
SUFFIXES = (".py", ".ts", ".tsx")
GENERATED = frozenset({"frontend/src/api/schema.d.ts"})


def source_modules() -> list[Path]:
    found: list[Path] = []
    for top in SOURCE_DIRS:
        base = ROOT / top
        if base.is_dir():
            found.extend(p for p in base.rglob("*") if p.suffix in SUFFIXES and p.is_file())
    return sorted(p for p in found if p.relative_to(ROOT).as_posix() not in GENERATED)


def line_count(path: Path) -> int:
    return len(path.read_text(encoding="utf-8").splitlines())


def test_the_walk_finds_the_modules() -> None:
    names = {p.relative_to(ROOT).as_posix() for p in source_modules()}
    assert {"controller/runtime.py", "backend/app.py", "frontend/src/main.tsx"} <= names
    assert not any(name.startswith("tests/") or "node_modules" in name for name in names)


def test_no_module_is_over_500_lines() -> None:
    long = {p.relative_to(ROOT).as_posix(): n for p in source_modules() if (n := line_count(p)) > MAX_LINES}
    assert not long, "modules over 500 lines (split them by what they do): " + ", ".join(
        f"{name} ({n})" for name, n in sorted(long.items())
    )
