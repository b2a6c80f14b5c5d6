"""Imports and other outputs never read as complete when they are not (recorder.atomic)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

from recorder.atomic import OutputError, atomic_outputs, temporary_path, write_back, write_text
from recorder.cli import main
from recorder.writer import DriveWriter

REPO_ROOT = Path(__file__).resolve().parents[2]


def test_outputs_appear_together_or_not_at_all(tmp_path):
    a, b = tmp_path / "a.parquet", tmp_path / "a.csv"
    b.write_text("old\n")
    with pytest.raises(RuntimeError), atomic_outputs(a, b) as (ta, tb):
        ta.write_text("new a")
        tb.write_text("new b")
        raise RuntimeError("failed half-way")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"] and b.read_text() == "old\n"
    with pytest.raises(KeyboardInterrupt), atomic_outputs(a) as (ta,):
        ta.write_text("interrupted")
        raise KeyboardInterrupt
    assert not a.exists() and not temporary_path(a).exists()
    with atomic_outputs(a, b) as (ta, tb):
        ta.write_text("new a")
        tb.write_text("new b")
        assert not a.exists() and b.read_text() == "old\n"  # nothing renamed before the end
    assert (a.read_text(), b.read_text()) == ("new a", "new b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "a.parquet"]
    with (
        pytest.raises(OutputError, match=r"c.json: nothing was written"),
        atomic_outputs(tmp_path / "c.json"),
    ):
        pass
    assert write_text(tmp_path / "sub" / "s.json", "{}\n").read_text() == "{}\n"


def test_an_interrupted_import_leaves_no_drive(tmp_path, capsys, monkeypatch, rust_example_pcap):
    out = tmp_path / "o.mcap"
    calls = 0
    real = DriveWriter.write_vlp16

    def interrupted(self, *args):
        nonlocal calls
        calls += 1
        if calls == 50:
            raise KeyboardInterrupt  # Ctrl-C half-way through the capture
        return real(self, *args)

    monkeypatch.setattr(DriveWriter, "write_vlp16", interrupted)
    assert main(["import", "--pcap", str(rust_example_pcap), "--out", str(out), "--quiet"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["canopycorr import: stopped by SIGINT; unfinished outputs removed"]
    assert list(tmp_path.iterdir()) == []  # neither the drive nor its temporary


def test_an_import_with_a_bad_ins_cell_leaves_no_drive(tmp_path, capsys, rust_example_pcap):
    bad = tmp_path / "bad.csv"
    bad.write_text(
        "time_utc_s,roll_deg,pitch_deg,yaw_deg,latitude_deg,longitude_deg,altitude_m\n"
        + "".join(f"{1.0 + i},0,0,0,40,-77,200\n" for i in range(5))
        + "7.0,0,0,0,40,-77,x\n"
    )
    out = tmp_path / "o.mcap"
    rc = main(
        ["import", "--pcap", str(rust_example_pcap), "--ins-csv", str(bad), "--out", str(out), "--quiet"]
    )
    assert rc == 2
    assert "altitude_m" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv"]


_FULL_DISK_IMPORT = textwrap.dedent(
    """
    import resource, signal, sys
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (60_000, 60_000))
    from recorder.cli import main
    sys.exit(main(sys.argv[1:]))
    """
)


def test_an_import_onto_a_full_disk_fails_naming_the_file(tmp_path, rust_vlp16_pcap):
    out = tmp_path / "o.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    cmd = [sys.executable, "-c", _FULL_DISK_IMPORT, "import", "--pcap", str(rust_vlp16_pcap)]
    done = subprocess.run(
        [*cmd, "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=120, env=env
    )
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "wrote" not in done.stdout
    assert done.stderr.strip().splitlines() == [
        f"canopycorr import: {out}: not written completely (File too large)"
    ]
    assert list(tmp_path.iterdir()) == []


def _synced_paths(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Record the file each fdatasync is called on (its path, read back from /proc)."""
    synced: list[str] = []
    real = os.fdatasync

    def fdatasync(fd: int) -> None:
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    monkeypatch.setattr(os, "fdatasync", fdatasync)
    return synced


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="reads the synced file's name in /proc")
def test_write_back_syncs_the_file_on_a_thread_and_leaves_it_as_it_was(tmp_path, monkeypatch):
    synced = _synced_paths(monkeypatch)
    out = tmp_path / "r.rrd"
    out.write_bytes(b"recording" * 1000)
    thread = write_back(out)  # returns at once; the sync runs on its own thread
    thread.join(timeout=10)
    assert not thread.is_alive() and synced == [str(out)], synced
    assert out.read_bytes() == b"recording" * 1000


def test_write_back_of_a_file_that_is_gone_raises_nothing(tmp_path, monkeypatch):
    # The commit's own fsync is what reports a problem; the early write-back only saves it time.
    raised: list[object] = []
    monkeypatch.setattr(threading, "excepthook", raised.append)
    thread = write_back(tmp_path / "never-written.rrd")
    thread.join(timeout=10)
    assert not thread.is_alive() and raised == []
