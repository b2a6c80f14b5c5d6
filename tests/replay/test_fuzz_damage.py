"""A fixed, seeded corpus of damaged copies of a small drive through the readers behind ``info``,
``replay`` and ``check``: every failure is the project's own error, and a read that succeeds on a
damaged copy either reported the damage or gave exactly the intact file's data."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from replay_fixtures import sim_drive
from test_drive_damage import full_chunk

from canopycorr.errors import CanopycorrError
from recorder.info import drive_info
from replay.check import check_drive
from replay.engine import ReplayConfig, run_replay
from replay.reader import iter_scans, read_drive_info, read_ins, read_truth

SECONDS, SEED = 4.0, 11  # the drive of test_drive_damage: simulated once per session
FLIPS = [1] * 6 + [8] * 4 + [64] * 2
CUTS = 3


@pytest.fixture(scope="module")
def drive(sim_cache: Path) -> Path:
    return sim_drive(sim_cache, "site3", seconds=SECONDS, seed=SEED)


def replay_data(path: Path, recover: bool) -> tuple[tuple[str, ...], Any]:
    """(damage reported, everything the replay reads), in the replay's order."""
    info = read_drive_info(path, recover=recover)
    ins = read_ins(path, recover=recover)
    scans = [(s.stamp_ns, s.points.tobytes(), s.dt_s.tobytes()) for s in iter_scans(path, recover=recover)]
    truth = read_truth(path, recover=recover)
    truth_rows = None if truth is None else (truth.t_s.tobytes(), truth.rotation.tobytes())
    return info.damage, (info.metadata, ins.t_ns.tobytes(), ins.values.tobytes(), scans, truth_rows)


def info_data(path: Path, recover: bool | None) -> tuple[bool, Any]:
    info = drive_info(path, recover=recover)
    return info.intact, (info.streams, info.metadata, info.start_ns, info.end_ns)


def corpus(raw: bytes) -> list[tuple[str, bytes]]:
    rng = np.random.default_rng(2024)
    out = []
    for n in FLIPS:
        b = bytearray(raw)
        for pos in rng.choice(len(b), size=n, replace=False).tolist():
            b[pos] ^= int(rng.integers(1, 256))
        out.append((f"{n} byte(s) flipped", bytes(b)))
    for _ in range(CUTS):
        cut = int(rng.integers(len(raw) // 10, len(raw)))
        out.append((f"cut at {cut}", raw[:cut]))
    return out


def test_damaged_copies_fail_cleanly_or_say_so(drive: Path, tmp_path: Path) -> None:
    intact_replay = {mode: replay_data(drive, mode)[1] for mode in (False, True)}
    intact_info = info_data(drive, None)[1]
    outcomes: dict[str, int] = {}
    for k, (what, data) in enumerate(corpus(drive.read_bytes())):
        bad = tmp_path / f"bad{k}.mcap"
        bad.write_bytes(data)
        cut = what.startswith("cut")
        for recover in (False, True):
            try:
                damage, got = replay_data(bad, recover)
            except CanopycorrError as e:  # the project's own error, naming the file
                assert str(bad) in str(e), f"{what}: {e}"
                outcomes["error"] = outcomes.get("error", 0) + 1
                continue
            if damage:
                outcomes["reported"] = outcomes.get("reported", 0) + 1
            elif cut:  # a truncation keeps a prefix of the drive: its scans are the intact ones
                scans, intact_scans = got[3], intact_replay[recover][3]
                assert scans == intact_scans[: len(scans)], what
                outcomes["prefix"] = outcomes.get("prefix", 0) + 1
            else:
                assert got == intact_replay[recover], f"{what} (recover={recover}): silently different data"
                outcomes["same"] = outcomes.get("same", 0) + 1
        for recover_info in (None, True):
            try:
                intact, got = info_data(bad, recover_info)
            except CanopycorrError as e:
                assert str(bad) in str(e), f"{what}: {e}"
                continue
            if intact:
                assert got == intact_info, f"{what}: info calls a changed file intact"
        bad.unlink()
    assert outcomes.get("error", 0) > 0 and outcomes.get("reported", 0) > 0, outcomes


def test_check_and_replay_of_a_damaged_copy(drive: Path, tmp_path: Path) -> None:
    """The whole replay: plain stops with the chunk's offset, recover lists what it skipped."""
    raw = bytearray(drive.read_bytes())
    offset, length, _, _ = full_chunk(drive)
    raw[offset + length // 3] ^= 0x10
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(raw))
    golden = tmp_path / "golden.json"
    config = ReplayConfig(workers=0)
    with pytest.raises(
        CanopycorrError, match=rf"chunk at offset {offset} is damaged \(CRC mismatch\).*--recover"
    ):
        check_drive(bad, golden, update=True, config=config)
    out = run_replay(bad, ReplayConfig(workers=0, recover=True))
    assert len(out.stats.damaged) == 1 and f"chunk at offset {offset} is damaged (CRC" in out.stats.damaged[0]
    assert out.stats.scans > 0
