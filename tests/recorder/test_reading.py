"""Reading drives: seeking and recover mode agree, log-time order, time ranges, truncation."""

from __future__ import annotations

import random
import shutil

import pytest

from recorder import logformat as lf
from recorder.reading import DriveReadError, iter_decoded, open_drive, repair_drive
from recorder.records import InsSolution
from recorder.writer import DriveWriter


def sol(t: int) -> InsSolution:
    return InsSolution(t, 0.0, 0.0, 90.0, 40.0, -77.0, 200.0)


def write_jittered(path, n: int = 3000, seed: int = 1) -> list[int]:
    """INS solutions every 1 ms, written with up to 100 ms of disorder (as threads deliver them)."""
    rng = random.Random(seed)
    times = [1_000_000_000 + i * 1_000_000 for i in range(n)]
    order = sorted(range(n), key=lambda i: times[i] + rng.randint(0, 100_000_000))
    with DriveWriter(path, chunk_size=16_384) as w:
        for i in order:
            w.write_ins_solution(times[i], sol(times[i]))
    return times


def test_seeking_and_recover_give_the_same_messages_in_log_time_order(tmp_path):
    path = tmp_path / "j.mcap"
    times = write_jittered(path)
    with open_drive(path) as d:
        assert d.has_summary and not d.recover
        seek = [(m.topic, m.log_time_ns, m.data) for m in d.messages()]
        counts = d.message_counts()
    with open_drive(path, recover=True) as d:
        rec = [(m.topic, m.log_time_ns, m.data) for m in d.messages()]
        assert d.report.out_of_order == 0 and d.report.stopped_reason == "footer"
        assert d.message_counts() == counts
    assert [t for _, t, _ in seek] == sorted(t for _, t, _ in seek)
    assert sorted(seek) == sorted(rec)
    assert [t for _, t, _ in rec] == sorted(t for _, t, _ in rec)
    assert counts == {lf.TOPIC_INS_SOLUTION: 3000, lf.TOPIC_INS_IMU: 3000, lf.TOPIC_INS_FIX: 3000}
    assert [t for topic, t, _ in seek if topic == lf.TOPIC_INS_SOLUTION] == times


def test_time_range_is_half_open(tmp_path):
    path = tmp_path / "r.mcap"
    times = write_jittered(path, n=500)
    lo, hi = times[100], times[200]
    for recover in (False, True):
        got = [
            s.device_time_ns
            for _, s in iter_decoded(path, [lf.TOPIC_INS_SOLUTION], start_ns=lo, end_ns=hi, recover=recover)
        ]
        assert got == times[100:200]


def test_truncated_file_reads_in_recover_mode_only(tmp_path):
    path = tmp_path / "t.mcap"
    times = write_jittered(path)
    cut = tmp_path / "cut.mcap"
    shutil.copy(path, cut)
    size = cut.stat().st_size
    with open(cut, "r+b") as f:
        f.truncate(size * 6 // 10)
    with pytest.raises(DriveReadError, match="no summary"):
        open_drive(cut, recover=False)
    with open_drive(cut) as d:
        assert not d.has_summary and d.recover
        got = [s.device_time_ns for _, s in d.decoded([lf.TOPIC_INS_SOLUTION])]
        # the cut lands inside a record (EndOfFile) or inside a record's length field (truncated record)
        assert f"of {size * 6 // 10} bytes (the last complete record)" in d.report.stopped_reason
        assert 0 < d.report.bytes_read <= size * 6 // 10
        assert d.metadata()[lf.METADATA_RECORDING][lf.KEY_LOG_FORMAT_VERSION] == lf.LOG_FORMAT_VERSION
        assert set(d.topics()) == {lf.TOPIC_INS_SOLUTION, lf.TOPIC_INS_IMU, lf.TOPIC_INS_FIX}
    # every complete chunk survives: a prefix of the drive (up to the writer's disorder) and nothing else
    assert 0.3 * len(times) < len(got) < 0.7 * len(times)
    assert got == sorted(got) and set(got) <= set(times)
    assert set(times[: len(got) - 200]) <= set(got)


def test_not_an_mcap_file_is_named(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"hello world, not mcap")
    with pytest.raises(DriveReadError, match=r"x.mcap: not an MCAP file"):
        open_drive(bad)
    with pytest.raises(DriveReadError, match="cannot open"):
        open_drive(tmp_path / "missing.mcap")


def test_unknown_schema_decode_is_named(tmp_path):
    from recorder.reading import DriveMessage

    with pytest.raises(DriveReadError, match="no decoder for schema 'std_msgs/msg/String'"):
        DriveMessage("/x", "std_msgs/msg/String", 0, 0, 0, b"").decode()


def test_repair_makes_a_cut_drive_readable_by_rosbags(tmp_path, rosbags_check):
    path = tmp_path / "t.mcap"
    write_jittered(path)
    cut = tmp_path / "cut.mcap"
    shutil.copy(path, cut)
    with open(cut, "r+b") as f:
        f.truncate(cut.stat().st_size // 2)
    with pytest.raises(Exception, match="magic"):
        rosbags_check(cut)
    fixed = tmp_path / "fixed.mcap"
    counts = repair_drive(cut, fixed)
    with open_drive(cut) as d:
        assert counts == d.message_counts()
        want = [(m.topic, m.log_time_ns, m.data) for m in d.messages()]
    with open_drive(fixed) as d:
        assert d.has_summary
        assert [(m.topic, m.log_time_ns, m.data) for m in d.messages()] == want
        assert d.metadata()["canopycorr.repair"]["source"] == "cut.mcap"
        assert lf.METADATA_RECORDING in d.metadata()
    assert rosbags_check(fixed) == counts
    with pytest.raises(DriveReadError, match="different output"):
        repair_drive(cut, cut)
