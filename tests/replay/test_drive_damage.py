"""Damaged drives: a damaged chunk or record is never read as data; plain reading stops naming its
offset, recover mode skips just it (saying so) and reads on; recover that finds nothing fails."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from replay_fixtures import sim_drive

from recorder import logformat as lf
from recorder.info import drive_info, format_info
from recorder.reading import DamagedDriveError, DriveReadError, check_integrity, open_drive, repair_drive
from recorder.salvage import MCAP_MAGIC
from replay.engine import ReplayConfig, run_replay
from replay.reader import ReplayInputError, iter_scans, read_drive_info, read_ins

SECONDS = 4.0
SEED = 11


@pytest.fixture(scope="module")
def drive(sim_cache: Path) -> Path:
    return sim_drive(sim_cache, "site3", seconds=SECONDS, seed=SEED)


def top_records(path: Path) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the data section's records, read by hand."""
    raw = path.read_bytes()
    out, pos = [], len(MCAP_MAGIC)
    while pos + 9 <= len(raw):
        op, length = struct.unpack_from("<BQ", raw, pos)
        out.append((pos, op, length))
        if op == 0x0F:
            break
        pos += 9 + length
    return out


def damaged(src: Path, dst: Path, offset: int, xor: int = 0x40) -> Path:
    raw = bytearray(src.read_bytes())
    raw[offset] ^= xor
    dst.write_bytes(bytes(raw))
    return dst


def chunks(path: Path) -> list[tuple[int, int, int, int]]:
    """(offset, length, first, last log time) of every chunk."""
    raw = path.read_bytes()
    out = []
    for pos, op, length in top_records(path):
        if op == 0x06:
            start, end = struct.unpack_from("<QQ", raw, pos + 9)
            out.append((pos, length, start, end))
    return out


def full_chunk(path: Path, rank: int = 0) -> tuple[int, int, int, int]:
    """The ``rank``-th largest chunk after the first: one that holds every topic (the recorder
    also closes small chunks when it flushes, whose contents depend on the machine's load)."""
    return sorted(chunks(path)[1:], key=lambda c: -c[1])[rank]


def messages(path: Path, recover: bool) -> list[tuple[str, int, bytes]]:
    with open_drive(path, recover=recover) as d:
        return sorted((m.topic, m.log_time_ns, m.data) for m in d.messages())


def test_a_flipped_byte_in_a_chunk_is_never_read_as_data(drive: Path, tmp_path: Path) -> None:
    offset, length, start, end = full_chunk(drive)
    bad = damaged(drive, tmp_path / "bad.mcap", offset + length // 2)
    with pytest.raises(DamagedDriveError, match=rf"chunk at offset {offset} is damaged \(CRC mismatch\)"):
        messages(bad, recover=False)
    with pytest.raises(DamagedDriveError, match=rf"chunk at offset {offset} is damaged.*--recover"):
        read_ins(bad)
    with pytest.raises(DamagedDriveError, match=rf"chunk at offset {offset}"):
        sum(1 for _ in iter_scans(bad))
    # recover: exactly the intact file's messages but the damaged chunk's
    with open_drive(drive) as d:
        every = [(m.topic, m.log_time_ns, m.data) for m in d.messages()]
    with open_drive(bad, recover=True) as d:
        got = sorted((m.topic, m.log_time_ns, m.data) for m in d.messages())
        assert [x.offset for x in d.report.damage] == [offset]
        assert d.report.stopped_reason == "footer"
    lost = [m for m in every if start <= m[1] <= end]
    assert 0 < len(lost) < len(every) // 3
    kept = sorted(m for m in every if m not in lost)
    assert len(got) >= len(kept) and set(kept) <= set(got) and set(got) <= set(every)
    lines = check_integrity(bad, recover=True)
    assert len(lines) == 1 and f"chunk at offset {offset} is damaged (CRC mismatch)" in lines[0]
    assert f"{(end - start) / 1e9:.2f} s" in lines[0] or "lost" in lines[0]


def test_info_reports_the_damaged_chunk_and_never_calls_the_file_clean(drive: Path, tmp_path: Path) -> None:
    offset, length, _, _ = full_chunk(drive, 1)
    bad = damaged(drive, tmp_path / "bad.mcap", offset + length - 5)
    for recover in (None, True):
        info = drive_info(bad, recover=recover)
        assert not info.intact and any(f"chunk at offset {offset}" in line for line in info.damage)
        text = format_info(info)
        assert "closed cleanly: yes" not in text and "DAMAGED" in text and str(offset) in text
    assert drive_info(drive).intact and "closed cleanly: yes" in format_info(drive_info(drive))


def test_a_flipped_first_chunk_length_loses_nothing_in_recover_mode(drive: Path, tmp_path: Path) -> None:
    offset = chunks(drive)[0][0]
    bad = damaged(drive, tmp_path / "len.mcap", offset + 6)  # a high byte of the record length
    intact = messages(drive, recover=True)
    with open_drive(bad, recover=True) as d:
        got = sorted((m.topic, m.log_time_ns, m.data) for m in d.messages())
        assert [x.offset for x in d.report.damage] == [offset]
    assert got == intact


def test_a_flipped_metadata_length_loses_nothing_in_recover_mode(drive: Path, tmp_path: Path) -> None:
    offset = next(pos for pos, op, _ in top_records(drive) if op == 0x0C)
    bad = damaged(drive, tmp_path / "meta.mcap", offset + 3)
    with open_drive(drive) as d:
        intact_meta = d.metadata()
    with open_drive(bad, recover=True) as d:
        assert d.metadata() == intact_meta
        assert [x.offset for x in d.report.damage] == [offset]
    assert messages(bad, recover=True) == messages(drive, recover=True)
    # the data-section CRC covers what has no CRC of its own: plain reading refuses the file
    with pytest.raises(DamagedDriveError, match=rf"metadata record at offset {offset} is damaged.*--recover"):
        read_drive_info(bad)


def test_a_changed_metadata_value_is_caught_by_the_data_section_crc(drive: Path, tmp_path: Path) -> None:
    raw = drive.read_bytes()
    at = raw.index(lf.LOG_FORMAT_VERSION.encode(), 0, chunks(drive)[0][0])
    bad = damaged(drive, tmp_path / "value.mcap", at, xor=0x01)
    with pytest.raises(
        DamagedDriveError, match=r"data-section CRC mismatch.*every chunk checks out.*--recover"
    ):
        check_integrity(bad, recover=False)
    info = drive_info(bad)
    assert info.data_crc_ok is False and not info.intact and "DAMAGED" in format_info(info)
    assert any("data-section CRC" in line for line in check_integrity(bad, recover=True))


def test_a_damaged_summary_is_never_used(drive: Path, tmp_path: Path) -> None:
    summary_start = struct.unpack_from("<Q", drive.read_bytes(), drive.stat().st_size - 8 - 20 - 9 + 9)[0]
    bad = damaged(drive, tmp_path / "summary.mcap", summary_start + 40)
    with pytest.raises(DamagedDriveError, match=rf"summary at offset {summary_start} is damaged \(CRC"):
        open_drive(bad, recover=False)
    with pytest.raises(DamagedDriveError, match="summary at offset"):
        read_ins(bad)
    assert messages(bad, recover=True) == messages(drive, recover=True)
    info = drive_info(bad)
    assert not info.intact and any("summary" in line for line in info.damage)


def test_recover_that_finds_nothing_fails(drive: Path, tmp_path: Path) -> None:
    raw = drive.read_bytes()
    first_chunk = chunks(drive)[0][0]
    cut = tmp_path / "nothing.mcap"
    cut.write_bytes(raw[: first_chunk + 100])  # the metadata, and the first chunk cut off
    with pytest.raises(ReplayInputError, match="no readable LiDAR data recovered from"):
        run_replay(cut, ReplayConfig(recover=True, workers=0))
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(MCAP_MAGIC + bytes(np.random.default_rng(3).integers(0, 256, 5000, dtype=np.uint8)))
    with pytest.raises(DriveReadError, match="no readable messages recovered from"):
        drive_info(garbage, recover=True)


def test_repair_skips_a_lost_first_chunk_and_says_so(drive: Path, tmp_path: Path) -> None:
    """The first chunk defines every channel: its loss still leaves the others' messages."""
    offset, length, _, end = chunks(drive)[0]
    bad = damaged(drive, tmp_path / "first.mcap", offset + length // 2)
    fixed = tmp_path / "fixed.mcap"
    counts = repair_drive(bad, fixed)
    intact = messages(drive, recover=False)
    got = messages(fixed, recover=False)
    assert set(got) <= set(intact) and sum(counts.values()) == len(got)
    assert set(got) >= {m for m in intact if m[1] > end} and len(got) < len(intact)
    with open_drive(fixed) as d:
        stopped = d.metadata()[lf.METADATA_REPAIR][lf.KEY_REPAIR_STOPPED]
    assert stopped.startswith("footer; 1 damaged chunk(s)/record(s) skipped") and str(offset) in stopped


def test_cli_names_the_damage_in_one_line(
    drive: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from replay.cli import main

    offset, length, _, _ = full_chunk(drive, 1)
    bad = damaged(drive, tmp_path / "bad.mcap", offset + length // 3)
    summary = tmp_path / "s.json"
    assert main(["replay", str(bad), "--quiet", "--workers", "0", "--summary", str(summary)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    # the flipped byte fails the chunk's CRC or, where it breaks the compressed stream, its decompression
    assert len(err) == 1 and f"chunk at offset {offset} is damaged (" in err[0]
    assert "CRC mismatch" in err[0] or "does not decompress" in err[0]
    assert not summary.exists()
    assert main(["info", str(bad)]) == 0
    out = capsys.readouterr().out
    assert "closed cleanly: yes" not in out and f"chunk at offset {offset} is damaged" in out
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(drive.read_bytes()[: chunks(drive)[0][0] + 50])
    assert (
        main(["replay", str(cut), "--quiet", "--workers", "0", "--recover", "--summary", str(summary)]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no readable LiDAR data recovered from" in err[0]
