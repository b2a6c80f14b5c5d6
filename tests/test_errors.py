"""Every exception the toolkit raises on purpose derives from one root per package."""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path

import pytest

from canopycorr.errors import CanopycorrError
from recorder.errors import RecorderError
from replay.errors import ReplayError

ROOTS = {"canopycorr": CanopycorrError, "recorder": RecorderError, "replay": ReplayError}


def _modules(package: str) -> list[str]:
    """The package's modules, found on disk beside its __init__ (not through sys.path, where the
    tests' folders of the same names also stand)."""
    root = Path(inspect.getfile(ROOTS[package])).parent
    names = []
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


@pytest.mark.parametrize("package", sorted(ROOTS))
def test_every_error_class_derives_from_its_package_root(package: str) -> None:
    root = ROOTS[package]
    found = []
    for name in _modules(package):
        if name.endswith("__main__"):
            continue
        module = importlib.import_module(name)
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ == name and issubclass(cls, Exception):
                found.append(cls)
                assert issubclass(cls, root), f"{name}.{cls.__name__} does not derive from {root.__name__}"
    assert found, f"no error classes found in {package}"


def test_package_roots_share_the_toolkit_root() -> None:
    assert issubclass(RecorderError, CanopycorrError)
    assert issubclass(ReplayError, CanopycorrError)
