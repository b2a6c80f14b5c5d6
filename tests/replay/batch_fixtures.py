"""Fixtures for batch tests: four short simulated drives and a corrupt one, their single-drive
replays (the reference every batch must equal) and golden files made from those replays."""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl
import rerun.chunk as rc
from replay_fixtures import sim_drive

from replay.check import golden_document
from replay.engine import ReplayConfig
from replay.run import replay_drive

#: Four 4 s drives (one tree each reaches nozzles this close) on every kind of slope.
DRIVES = (("site1", 11), ("site2", 22), ("site3", 33), ("site3", 34))
SECONDS = 4.0
CONFIG = ReplayConfig(models=("paper", "so3", "rigid"), distances_m=(0.5, 1.0), workers=0)
CLI_OPTIONS = ["--model", "all", "--distances", "0.5,1.0", "--quiet"]
CORRUPT = "corrupt"


@dataclass(frozen=True)
class Corpus:
    """A folder of drives (four good, one corrupt), each good one's single-drive results."""

    folder: Path
    names: tuple[str, ...]
    reference: dict[str, pl.DataFrame]
    goldens: dict[str, dict]

    def write_goldens(self, folder: Path) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        for name, doc in self.goldens.items():
            (folder / f"{name}.json").write_text(json.dumps(doc, indent=1) + "\n")
        return folder


def make_corpus(cache: Path, folder: Path) -> Corpus:
    folder.mkdir(parents=True, exist_ok=True)
    reference: dict[str, pl.DataFrame] = {}
    goldens: dict[str, dict] = {}
    names = []
    for site, seed in DRIVES:
        src = sim_drive(cache, site, seconds=SECONDS, seed=seed)
        name = f"{site}-seed{seed}"
        drive = folder / f"{name}.mcap"
        shutil.copyfile(src, drive)
        files = replay_drive(drive, CONFIG, progress=False)
        stats = files.output.stats
        reference[name] = files.table
        goldens[name] = golden_document(files.table, CONFIG, n_scans=stats.scans, n_points=stats.points)
        names.append(name)
    # A drive cut short: its header and a few records, no summary, no footer.
    (folder / f"{CORRUPT}.mcap").write_bytes(drive.read_bytes()[:5000])
    return Corpus(folder, tuple(names), reference, goldens)


def rrd_properties(rrd: Path) -> dict[str, dict[str, Any]]:
    """The recording properties of an .rrd: property name -> field -> value (one-element lists
    unwrapped), and ``RecordingInfo`` under "recording"."""
    reader = rc.RrdReader(str(rrd))
    store = reader.store(store=reader.recordings()[0])
    props: dict[str, dict[str, Any]] = {}
    for ch in store.stream().to_chunks():
        if not ch.entity_path.startswith("/__properties"):
            continue
        key = ch.entity_path.removeprefix("/__properties").strip("/") or "recording"
        for row in ch.to_record_batch().to_pylist():
            for field, value in row.items():
                if field.startswith("rerun."):
                    continue
                value = value[0] if isinstance(value, list) and len(value) == 1 else value
                props.setdefault(key, {})[field.split(":")[-1]] = value
    return props


def assert_batch_outputs(out: Path, corpus: Corpus, *, killed: str | None) -> None:
    """What every engine's batch over the corpus must leave: each drive's rows equal to its
    single-drive replay, the corrupt file one failure row, summary and recordings, no temporaries."""
    table = pl.scan_parquet(out / "results", hive_partitioning=True).collect()
    assert sorted(table["drive"].unique().to_list()) == sorted(corpus.names)
    for name, want in corpus.reference.items():
        got = table.filter(pl.col("drive") == name).drop("drive").sort(["tree_id", "model", "distance_m"])
        assert want.height > 0, name
        assert got.equals(want), name  # the same rows to the bit, none twice
    failures = pl.read_csv(out / "failures.csv")
    assert failures["drive"].to_list() == [CORRUPT]
    error = failures["error"][0]
    assert f"{CORRUPT}.mcap" in error and "\n" not in error, error

    summary = pl.read_parquet(out / "summary.parquet")
    every = pl.concat(list(corpus.reference.values()))
    for model in CONFIG.models:
        rows = summary.filter(
            (pl.col("drive") == "(all)") & (pl.col("model") == model) & pl.col("distance_m").is_null()
        )
        assert rows.height == 1
        sub = every.filter(pl.col("model") == model)
        assert rows["trees"][0] == sum(
            t.filter(pl.col("model") == model)["tree_id"].n_unique() for t in corpus.reference.values()
        )
        assert abs(rows["mean_offtarget_pct"][0] - sub["offtarget_pct"].mean()) < 1e-9
        assert abs(rows["mean_error_corrected_m"][0] - sub["error_corrected_m"].mean()) < 1e-12
    doc = json.loads((out / "summary.json").read_text())
    assert doc["drives"] == {"total": 5, "replayed": 4, "failed": 1, "interrupted": False}
    assert set(doc["summary"]) == {*corpus.names, "(all)"}

    assert sorted(p.stem for p in (out / "rrd").glob("*.rrd")) == sorted(corpus.names)
    for name, want in corpus.reference.items():
        props = rrd_properties(out / "rrd" / f"{name}.rrd")
        drive = corpus.folder / f"{name}.mcap"
        assert props["recording"]["name"] == name
        assert props["drive"]["site"] == name.split("-")[0]
        assert props["drive"]["sha256"] == hashlib.sha256(drive.read_bytes()).hexdigest()
        assert len(props["drive"]["date"]) == 10
        assert props["replay"]["models"] == list(CONFIG.models)
        assert props["results"]["trees"] == want["tree_id"].n_unique()
        assert props["results"]["rows"] == want.height
        rigid = want.filter(pl.col("model") == "rigid")["offtarget_pct"].mean()
        assert abs(props["results"]["rigid_mean_offtarget_pct"] - rigid) < 1e-12

    assert not [p for p in out.rglob("*") if ".tmp-" in p.name]
    if killed is not None:
        assert (out / f".killed-once-{killed}").exists()  # its first attempt did die
