"""Small modules with one job: no module of the project over 500 lines."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("canopycorr", "recorder", "replay", "blueprints", "benchmarks")
MAX_LINES = 500
#: Over the limit today and split in a later step: remove each from here with its split.
KNOWN_LONG: set[str] = set()


def test_no_module_is_over_500_lines() -> None:
    lengths = {
        path.relative_to(ROOT).as_posix(): len(path.read_text(encoding="utf-8").splitlines())
        for package in PACKAGES
        for path in (ROOT / package).rglob("*.py")
    }
    assert "recorder/logformat/__init__.py" in lengths
    long = {name: n for name, n in lengths.items() if n > MAX_LINES and name not in KNOWN_LONG}
    assert not long, long
