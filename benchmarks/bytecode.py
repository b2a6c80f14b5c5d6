"""The project's own modules compiled before start-up is timed.

An installed package runs from the bytecode pip compiled at install; an editable install leaves
the project's modules uncompiled, and where the environment sets ``PYTHONDONTWRITEBYTECODE`` every
process compiles them again (0.2-0.9 s of CPU over a replay's processes). The start-up benchmarks
time what a user runs, so they compile first, as ``make setup`` does; files already fresh are
skipped.
"""

from __future__ import annotations

import compileall
import importlib.util
from pathlib import Path

#: The project's packages, beside this one (the repository root).
PACKAGES = ("canopycorr", "recorder", "replay", "blueprints", "benchmarks")
ROOT = Path(__file__).resolve().parent.parent


def stale_sources(root: Path = ROOT) -> list[Path]:
    """Project sources whose bytecode is missing or older than the source."""
    stale = []
    for package in PACKAGES:
        for source in sorted((root / package).rglob("*.py")):
            cached = Path(importlib.util.cache_from_source(str(source)))
            if not cached.exists() or cached.stat().st_mtime < source.stat().st_mtime:
                stale.append(source)
    return stale


def compile_project(root: Path = ROOT) -> str:
    """Compile the stale sources; one line saying what was done, for the benchmark's output."""
    stale = stale_sources(root)
    if not stale:
        return "project bytecode: fresh"
    ok = all(compileall.compile_file(str(p), quiet=1) for p in stale)
    if not ok:
        raise SystemExit("project bytecode: a source failed to compile (see above)")
    return f"project bytecode: compiled {len(stale)} module(s) first, as `make setup` does"
