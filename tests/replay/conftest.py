"""Session cache for simulated drives, shared across pytest-xdist workers."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def sim_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # The parent of the per-worker base temp is common to every xdist worker of the run.
    root = tmp_path_factory.getbasetemp()
    shared = (root.parent if root.name.startswith("popen-gw") else root) / "replay-sim-drives"
    shared.mkdir(parents=True, exist_ok=True)
    return shared
