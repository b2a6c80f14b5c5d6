"""The project's bytecode, compiled by ``make setup`` and before the start-up benchmarks."""

from __future__ import annotations

import importlib.util
import os
import re
from pathlib import Path

import pytest

from benchmarks import bytecode

ROOT = Path(__file__).resolve().parent.parent


def _tree(root: Path) -> list[Path]:
    sources = []
    for package in bytecode.PACKAGES:
        (root / package).mkdir()
        for name in ("__init__.py", "a.py"):
            path = root / package / name
            path.write_text("X = 1\n")
            sources.append(path)
    return sources


def test_makefile_setup_compiles_every_package() -> None:
    makefile = (ROOT / "Makefile").read_text()
    line = re.search(r"^\t\$\(BIN\)/python -m compileall -q (.+)$", makefile, re.M)
    assert line is not None, "make setup compiles the project"
    assert tuple(line.group(1).split()) == bytecode.PACKAGES
    # and it is part of the setup target every quick-start command goes through
    setup = makefile.split("\nsetup: $(STAMP)\n", 1)[1].split("\n\n", 1)[0]
    assert "compileall" in setup


def test_sources_without_bytecode_are_stale_then_compiled(tmp_path: Path) -> None:
    sources = _tree(tmp_path)
    assert bytecode.stale_sources(tmp_path) == sources
    assert bytecode.compile_project(tmp_path) == (
        f"project bytecode: compiled {len(sources)} module(s) first, as `make setup` does"
    )
    assert bytecode.stale_sources(tmp_path) == []
    assert bytecode.compile_project(tmp_path) == "project bytecode: fresh"


def test_a_source_newer_than_its_bytecode_is_stale(tmp_path: Path) -> None:
    sources = _tree(tmp_path)
    bytecode.compile_project(tmp_path)
    edited = sources[3]
    later = Path(importlib.util.cache_from_source(str(edited))).stat().st_mtime + 10
    edited.write_text("X = 2\n")
    os.utime(edited, (later, later))
    assert bytecode.stale_sources(tmp_path) == [edited]


def test_a_source_that_does_not_compile_stops_the_benchmark(tmp_path: Path) -> None:
    sources = _tree(tmp_path)
    sources[0].write_text("def broken(:\n")
    with pytest.raises(SystemExit, match="failed to compile"):
        bytecode.compile_project(tmp_path)
