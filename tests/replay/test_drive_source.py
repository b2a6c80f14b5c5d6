"""A replay opens its drive once: one open for the summary, metadata and integrity, then one
streaming pass per topic group (position packets, INS, LiDAR, truth), none parsing the summary
again."""

from __future__ import annotations

import io
import os
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import mcap.reader
import pytest
from replay_fixtures import sim_drive

import recorder.reading as rd
from replay.engine import ReplayConfig, run_replay
from replay.source import DriveSource, ScanSource

#: The drive's own open (plus its data-section CRC check) and one pass each over the position
#: packets, the INS, the LiDAR and the truth of a GPS-locked simulated drive.
MAX_FILE_HANDLES = 6


@pytest.fixture
def opens(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[Counter[str], list[Path]]]:
    """Counts of drives opened, summaries parsed and file handles taken on the watched paths."""
    counts: Counter[str] = Counter()
    watched: list[Path] = []
    init, get_summary, io_open, os_open = (
        rd.Drive.__init__,
        mcap.reader.SeekingReader.get_summary,
        io.open,
        os.open,
    )

    def is_watched(file: Any) -> bool:
        return isinstance(file, (str, os.PathLike)) and Path(file).resolve() in watched

    def counting_init(self: rd.Drive, *a: Any, **k: Any) -> None:
        counts["drive"] += 1
        init(self, *a, **k)

    def counting_summary(self: mcap.reader.SeekingReader) -> Any:
        counts["summary"] += self._summary is None  # a parse, not the cached one
        return get_summary(self)

    def counting_open(file: Any, *a: Any, **k: Any) -> Any:
        counts["file"] += is_watched(file)
        return io_open(file, *a, **k)

    def counting_os_open(file: Any, *a: Any, **k: Any) -> int:
        counts["file"] += is_watched(file)
        return os_open(file, *a, **k)

    monkeypatch.setattr(rd.Drive, "__init__", counting_init)
    monkeypatch.setattr(mcap.reader.SeekingReader, "get_summary", counting_summary)
    monkeypatch.setattr(io, "open", counting_open)
    monkeypatch.setattr("builtins.open", counting_open)
    monkeypatch.setattr(os, "open", counting_os_open)
    yield counts, watched


def test_a_replay_opens_the_drive_once(sim_cache: Path, opens: tuple[Counter[str], list[Path]]) -> None:
    counts, watched = opens
    drive = sim_drive(sim_cache, "site1")
    watched.append(drive.resolve())
    out = run_replay(drive, ReplayConfig(workers=0))
    assert out.stats.scans > 0 and out.stats.simulated
    assert counts["drive"] == 1, counts  # before the source: 2 (3 with replay_drive's count)
    assert counts["summary"] == 1, counts  # before: 7
    assert counts["file"] <= MAX_FILE_HANDLES, counts  # before: 13


def test_the_source_reads_once_what_the_replay_asks(sim_cache: Path) -> None:
    source: ScanSource = DriveSource.open(sim_drive(sim_cache, "site1"))
    assert source.simulated
    assert source.info.lidar_model is not None
    assert source.times() is source.times()  # resolved once
    count = source.lidar_count()
    assert count is not None and count > 0
    assert sum(1 for _ in source.scans(start_ns=None, end_ns=None, model=None, time_base=None)) == count
    assert source.truth_window() is not None
