"""The package layering of docs/architecture.md, checked on every import statement of the source."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("canopycorr", "recorder", "blueprints", "replay")
#: Third-party packages the method library may use (it may not touch files, sockets, MCAP or Rerun).
METHOD_THIRD_PARTY = {"numpy", "scipy", "shapely", "pythoncdt", "typing_extensions"}
#: Which of the project's own packages each package may import.
MAY_IMPORT = {
    "canopycorr": {"canopycorr"},
    "recorder": {"recorder", "canopycorr"},
    "blueprints": {"blueprints", "canopycorr"},
    "replay": set(PACKAGES),
}


def _imports(path: Path) -> set[str]:
    """Top-level names of every module an import statement in the file names (relative: none)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def _sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", PACKAGES)
def test_a_package_imports_only_the_packages_below_it(package: str) -> None:
    files = _sources(package)
    assert files, package
    wrong = {
        f"{path.relative_to(ROOT)}: {name}"
        for path in files
        for name in _imports(path) & set(PACKAGES)
        if name not in MAY_IMPORT[package]
    }
    assert not wrong, sorted(wrong)


def test_the_method_library_uses_only_its_numeric_dependencies() -> None:
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    wrong = {
        f"{path.relative_to(ROOT)}: {name}"
        for path in _sources("canopycorr")
        for name in _imports(path)
        if name not in stdlib | METHOD_THIRD_PARTY | {"canopycorr"}
    }
    assert not wrong, sorted(wrong)
    io = {"socket", "mcap", "rerun", "serial", "polars"}
    assert not {n for p in _sources("canopycorr") for n in _imports(p)} & io
