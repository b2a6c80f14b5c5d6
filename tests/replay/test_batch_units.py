"""The batch's parts that need no replay: which drives, the summary maths, the written files."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest

from replay.batch.drives import drive_name, find_drives
from replay.batch.errors import BatchError
from replay.batch.fleet import BatchSettings
from replay.batch.outputs import failures_table, read_results, summary_table, sweep_temporaries, write_atomic
from replay.batch.task import DriveOutcome, error_line
from replay.cli import main


def _touch(*paths: Path) -> None:
    for p in paths:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"x" * 3)


def test_drives_from_files_folders_and_globs_each_once(tmp_path: Path) -> None:
    a, b, c = tmp_path / "s" / "b.mcap", tmp_path / "s" / "a.mcap", tmp_path / "t" / "c.mcap"
    _touch(a, b, c, tmp_path / "s" / "notes.txt")
    drives = find_drives([str(c), str(tmp_path / "s"), str(a), f"{tmp_path}/*/*.mcap"])
    assert [d.name for d in drives] == ["c", "a", "b"]  # given order; a folder sorted; no repeats
    assert drives[0].size_bytes == 3


def test_no_drive_and_clashing_names_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(BatchError, match="no drive found"):
        find_drives([f"{tmp_path}/*.mcap"])
    with pytest.raises(BatchError, match="no such file or folder"):
        find_drives([str(tmp_path / "nope.mcap")])
    _touch(tmp_path / "x" / "d.mcap", tmp_path / "y" / "d.mcap")
    with pytest.raises(BatchError, match="two drives are named 'd'"):
        find_drives([str(tmp_path / "x"), str(tmp_path / "y")])


def test_drive_names_are_safe_partition_values() -> None:
    assert drive_name(Path("2024-05-01 row 3=a.mcap")) == "2024-05-01_row_3_a"
    assert drive_name(Path("site1-seed11.mcap")) == "site1-seed11"


def test_summary_over_drives_models_and_distances_exact() -> None:
    table = pl.DataFrame(
        {
            "drive": ["a", "a", "a", "b", "b"],
            "tree_id": [0, 0, 1, 0, 0],
            "model": ["paper"] * 5,
            "distance_m": [1.0, 2.0, 1.0, 1.0, 2.0],
            "offtarget_pct": [1.0, 2.0, 3.0, 4.0, 6.0],
            "error_uncorrected_m": [None, None, None, 0.5, 0.25],
            "error_corrected_m": [None, None, None, 0.125, 0.375],
        }
    )
    s = summary_table(table)

    def row(drive: str, dist: float | None) -> dict:
        cond = pl.col("distance_m").is_null() if dist is None else pl.col("distance_m") == dist
        rows = s.filter((pl.col("drive") == drive) & cond).to_dicts()
        assert len(rows) == 1
        return rows[0]

    assert row("a", None)["trees"] == 2 and row("a", None)["mean_offtarget_pct"] == 2.0
    assert row("a", None)["mean_error_corrected_m"] is None  # no truth: no error, not zero
    assert row("a", 1.0)["mean_offtarget_pct"] == 2.0 and row("a", 2.0)["trees"] == 1
    # over all drives: trees of different drives are different trees, though their ids repeat
    assert row("(all)", None)["trees"] == 3 and row("(all)", None)["rows"] == 5
    assert row("(all)", None)["mean_offtarget_pct"] == 16.0 / 5
    assert row("(all)", 2.0)["mean_error_corrected_m"] == 0.375
    assert row("(all)", 1.0)["mean_offtarget_pct"] == pytest.approx(8.0 / 3, abs=1e-15)
    assert s["drive"].to_list()[-1] == "(all)" and s.height == 2 * 3 + 3


def test_results_read_back_with_string_drive_names(tmp_path: Path) -> None:
    for name in ("20240501", "b"):
        part = tmp_path / "results" / f"drive={name}" / "part-0.parquet"
        part.parent.mkdir(parents=True)
        pl.DataFrame({"tree_id": [1, 2]}).write_parquet(part)
    table = read_results(tmp_path)
    assert table.schema["drive"] == pl.String  # a date-like name stays a name
    assert sorted(table["drive"].to_list()) == ["20240501", "20240501", "b", "b"]
    assert read_results(tmp_path, ["b"])["drive"].to_list() == ["b", "b"]


def test_atomic_write_leaves_nothing_on_failure_and_sweep_removes_temporaries(tmp_path: Path) -> None:
    def broken(tmp: Path) -> None:
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomic(tmp_path / "summary.json", broken)
    assert list(tmp_path.iterdir()) == []
    write_atomic(tmp_path / "summary.json", lambda tmp: tmp.write_text("{}"))
    assert (tmp_path / "summary.json").read_text() == "{}"
    left = tmp_path / "results" / "drive=a" / ".part-0.parquet.tmp-123-abcd"
    _touch(left)
    assert sweep_temporaries(tmp_path) == [left] and not left.exists()
    assert (tmp_path / "summary.json").exists()


def test_failures_table_and_error_lines() -> None:
    rows = [DriveOutcome("a", "a.mcap"), DriveOutcome("b", "b.mcap", error="b.mcap: bad chunk at offset 8")]
    assert failures_table(rows).to_dicts() == [
        {"drive": "b", "path": "b.mcap", "error": "b.mcap: bad chunk at offset 8"}
    ]
    assert error_line(ValueError("x.mcap: bad\nmore")) == "x.mcap: bad"
    assert error_line(KeyError("k")) == "KeyError: 'k'"
    assert error_line(RuntimeError()) == "RuntimeError"


def test_settings_are_checked() -> None:
    with pytest.raises(BatchError, match="--address"):
        BatchSettings(engine="local", address="127.0.0.1:6379")
    with pytest.raises(BatchError, match="--jobs"):
        BatchSettings(jobs=0)
    with pytest.raises(BatchError, match="--engine"):
        BatchSettings(engine="dask")
    with pytest.raises(BatchError, match="--retries"):
        BatchSettings(retries=-1)


def test_cli_no_drive_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["batch", "replay", str(tmp_path / "empty"), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "no such file or folder" in err
    assert not (tmp_path / "out").exists()


def test_the_parser_loads_no_engine() -> None:
    code = (
        "import sys; import replay.cli as c;"
        "c.build_parser().parse_args(['batch', 'replay', 'd', '--out', 'o']);"
        "heavy = [m for m in ('ray', 'replay.batch.fleet', 'replay.batch.local') if m in sys.modules];"
        "print(heavy); sys.exit(1 if heavy else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def test_progress_line_counts_drives_trees_and_scales_the_eta_by_bytes(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import replay.batch.progress as progress

    now = [100.0]
    monkeypatch.setattr(progress.time, "monotonic", lambda: now[0])
    bar = progress.BatchProgress(4, 1000, desc="replay")
    now[0] = 110.0
    bar.done(DriveOutcome("a", "a.mcap", trees=30), 100)
    assert bar.postfix() == "3.0 trees/s, ETA 1:30"  # 10 s for 100 of 1000 bytes: 90 s to go
    bar.done(DriveOutcome("b", "b.mcap", error="bad"), 500)  # failed: out of the pace and the total
    assert bar.postfix() == "3.0 trees/s, ETA 0:40, 1 failed"  # 400 bytes to go
    bar.close()
    err = capsys.readouterr().err
    assert "replay 2/4 drives" in err and "ETA 0:40" in err
