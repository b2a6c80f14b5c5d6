"""The replay's logger sends its .rrd on to disk as it goes (recorder.atomic.write_back): at each
flush of the recording and as it ends, so that the commit's fsync at the end waits for little."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import replay.rerun_log as rerun_log
from replay.lidar import Scan
from replay.rerun_log import RerunLogger, open_recording


def _scan(index: int, n: int = 1000) -> Scan:
    rng = np.random.default_rng(index)
    points = rng.uniform(-5, 5, (n, 3)).astype(np.float32)
    dt = np.linspace(0.0, 0.1, n, dtype=np.float32)
    return Scan(index, 10**18 + index * 10**8, points, 1e9 + index * 0.1, dt, 75)


@pytest.fixture
def written_back(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    calls: list[Path] = []
    monkeypatch.setattr(rerun_log, "write_back", calls.append)
    return calls


def test_a_logger_with_a_file_sends_it_to_disk_at_each_flush_and_at_its_end(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, written_back: list[Path]
) -> None:
    monkeypatch.setattr(rerun_log, "FLUSH_POINTS", 1500)  # a flush every second full scan
    rrd = tmp_path / "r.rrd"
    logger = RerunLogger(open_recording(rrd=rrd), raw="full", file=rrd)
    try:
        for k in range(4):
            logger.scan(_scan(k), float(k))
        assert written_back == [rrd, rrd]  # after scans 2 and 4
        logger.end([])
        assert written_back == [rrd, rrd, rrd]
    finally:
        logger.close()
    assert rrd.stat().st_size > 0


def test_a_logger_without_a_file_sends_nothing(tmp_path: Path, written_back: list[Path]) -> None:
    logger = RerunLogger(open_recording(rrd=tmp_path / "r.rrd"), raw="full")  # e.g. a viewer's
    try:
        for k in range(2):
            logger.scan(_scan(k), float(k))
        logger.end([])
    finally:
        logger.close()
    assert written_back == []
