"""Shared fixtures for the method library's tests: the real decoded VLP-16 scan."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REAL_PCD = (
    Path(__file__).resolve().parents[2].parent
    / "shared"
    / "data"
    / "velodyne"
    / "nebula-vlp16-dual"
    / "1673400472138016708.pcd"
)
PCD_DTYPE = np.dtype(
    [
        ("x", "<f4"),
        ("y", "<f4"),
        ("z", "<f4"),
        ("intensity", "u1"),
        ("return_type", "u1"),
        ("channel", "<u2"),
        ("azimuth", "<f4"),
        ("elevation", "<f4"),
        ("distance", "<f4"),
        ("time_stamp", "<u4"),
    ]
)


@pytest.fixture(scope="session")
def real_scan() -> np.ndarray:
    """x, y, z (float64) of nebula's decoded VLP-16 dual-return scan (binary PCD, 32-byte points)."""
    if not REAL_PCD.is_file():
        pytest.skip(
            f"real capture not present: {REAL_PCD.name} (needs the shared data directory beside the repo)"
        )
    raw = REAL_PCD.read_bytes()
    start = raw.index(b"DATA binary\n") + len(b"DATA binary\n")
    rec = np.frombuffer(raw[start:], dtype=PCD_DTYPE)
    return np.c_[rec["x"], rec["y"], rec["z"]].astype(np.float64)
