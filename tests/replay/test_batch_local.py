"""``canopycorr batch`` on the local engine (worker processes, no Ray): four simulated drives and
a corrupt file, a worker killed mid-drive, goldens checked over the corpus."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import polars as pl
import pytest
from batch_fixtures import CLI_OPTIONS, CORRUPT, Corpus, assert_batch_outputs, make_corpus

from replay.batch.task import KILL_ONCE_ENV
from replay.cli import main
from replay.results import COLUMNS, epoch_seconds

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]


@pytest.fixture(scope="module")
def corpus(sim_cache: Path, tmp_path_factory: pytest.TempPathFactory) -> Corpus:
    return make_corpus(sim_cache, tmp_path_factory.mktemp("batch-local-drives"))


def test_local_batch_equals_single_drive_replays(
    corpus: Corpus, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    killed = corpus.names[1]
    monkeypatch.setenv(KILL_ONCE_ENV, killed)  # its first attempt dies mid-drive: retried, no duplicates
    out = tmp_path / "out"
    first = corpus.folder / f"{corpus.names[0]}.mcap"
    # the folder, one of its files again and a glob over it: every drive once
    args = [str(corpus.folder), str(first), f"{corpus.folder}/*.mcap", "--out", str(out)]
    code = main(["batch", "replay", *args, "--engine", "local", "--jobs", "2", *CLI_OPTIONS])
    printed = capsys.readouterr().out
    assert code == 1, printed  # one drive failed
    assert "4 drive(s) done, 1 failed" in printed and f"failed: {CORRUPT}:" in printed
    assert_batch_outputs(out, corpus, killed=killed)


def test_retries_used_up_make_a_failure_row_and_spare_the_drive_beside_it(
    corpus: Corpus, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    name, beside = corpus.names[0], corpus.names[1]
    out = tmp_path / "out"
    stale = out / "results" / f"drive={name}" / "part-0.parquet"
    stale.parent.mkdir(parents=True)
    corpus.reference[name].write_parquet(stale)  # an earlier batch's partition
    monkeypatch.setenv(KILL_ONCE_ENV, name)
    drives = [str(corpus.folder / f"{n}.mcap") for n in (name, beside)]
    code = main(
        ["batch", "replay", *drives, "--out", str(out), "--retries", "0", "--jobs", "2", *CLI_OPTIONS]
    )
    assert code == 1
    failures = pl.read_csv(out / "failures.csv")
    assert failures["drive"].to_list() == [name]  # the drive whose worker died, not its neighbour
    assert "worker process died 1 time(s)" in failures["error"][0]
    assert not stale.exists()  # a failed drive shows no results from before
    table = pl.scan_parquet(out / "results", hive_partitioning=True).collect()
    assert table["drive"].unique().to_list() == [beside]
    assert table.drop("drive").equals(corpus.reference[beside])
    assert not [p for p in out.rglob("*") if ".tmp-" in p.name]


def test_batch_check_names_the_drifted_drive_and_the_missing_golden(
    corpus: Corpus, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    goldens = corpus.write_goldens(tmp_path / "golden")
    drifted, missing, fine = corpus.names[0], corpus.names[2], corpus.names[3]
    doc = json.loads((goldens / f"{drifted}.json").read_text())
    doc["rows"][0]["offtarget_pct"] += 0.5
    (goldens / f"{drifted}.json").write_text(json.dumps(doc))
    (goldens / f"{missing}.json").unlink()
    drives = [str(corpus.folder / f"{n}.mcap") for n in (drifted, missing, fine)]
    report = tmp_path / "report"
    code = main(["batch", "check", *drives, "--golden-dir", str(goldens), "--out", str(report), "--quiet"])
    printed = capsys.readouterr().out
    assert code == 1, printed
    assert f"{drifted}: 1 value(s) drifted" in printed
    drift_rows = [line for line in printed.splitlines() if "offtarget_pct" in line]
    assert len(drift_rows) == 1 and drift_rows[0].startswith(drifted), printed
    assert f"{missing}: FAILED:" in printed and "no such golden file" in printed
    assert f"{fine}: {corpus.reference[fine].height} rows match" in printed
    drifts = pl.read_csv(report / "drifts.csv")
    assert drifts["drive"].to_list() == [drifted] and drifts["column"].to_list() == ["offtarget_pct"]
    assert pl.read_csv(report / "failures.csv")["drive"].to_list() == [missing]

    # --update writes the missing golden with the command's settings; then the corpus passes
    code = main(["batch", "check", drives[1], "--golden-dir", str(goldens), "--update", *CLI_OPTIONS])
    assert code == 0
    written = json.loads((goldens / f"{missing}.json").read_text())
    assert written["rows"] == epoch_seconds(corpus.reference[missing].select(COLUMNS)).to_dicts()
    assert written["replay"]["distances_m"] == [0.5, 1.0]


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (read from /proc)."""
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            parents[int(stat.parent.name)] = int(fields[1])
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {p for p, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def test_ctrl_c_stops_the_batch_cleanly(corpus: Corpus, tmp_path: Path) -> None:
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "replay", "batch", "replay", str(corpus.folder), "--out", str(out)]
    cmd += ["--jobs", "1", *CLI_OPTIONS]
    proc = subprocess.Popen(
        cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    children: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while not list(out.glob("results/drive=*/part-0.parquet")) and proc.poll() is None:
            assert time.monotonic() < deadline, "no drive finished in time"
            time.sleep(0.05)
        children = _descendants(proc.pid)
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    assert proc.returncode == 130, stdout + stderr
    # no worker left behind: each ends within a bounded time of the batch (the resource tracker
    # notices its last user gone only once that user's pipe closes)
    deadline = time.monotonic() + 10
    while [p for p in children if _alive(p)] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert children and not [p for p in children if _alive(p)]
    assert not [p for p in out.rglob("*") if ".tmp-" in p.name]
    done = json.loads((out / "summary.json").read_text())["drives"]
    assert done["interrupted"] and done["replayed"] < 4
    table = pl.scan_parquet(out / "results", hive_partitioning=True).collect()
    for name in table["drive"].unique().to_list():  # what was written is whole
        got = table.filter(pl.col("drive") == name).drop("drive").sort(["tree_id", "model", "distance_m"])
        assert got.equals(corpus.reference[name]), name
