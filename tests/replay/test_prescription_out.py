"""``replay --prescription-out``: the table, its read-back, the summary's spray scores."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from replay_fixtures import sim_drive

from canopycorr.prescription import DEFAULT_SECTIONS
from canopycorr.timeline import InsTimeline
from replay.band import BandScan
from replay.cli import EXIT_OK, main
from replay.engine import ReplayConfig, run_replay
from replay.prescribe import PrescriptionConfig
from replay.prescription_out import (
    PRESCRIPTION_COLUMNS,
    PRESCRIPTION_TABLE,
    PrescriptionFileError,
    prescriptions_of,
    read_prescriptions,
)
from replay.prescription_stage import PrescriptionStage

MODELS = ("none", "rigid", "so3")
DISTANCES = (2.44, 4.88, 7.32)


@pytest.fixture(scope="module")
def site3_prescribed(
    sim_cache: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, dict[str, Any]]:
    """The short site3 drive through ``canopycorr replay --prescription-out`` with two models."""
    drive = sim_drive(sim_cache, "site3")
    out = tmp_path_factory.mktemp("prescriptions")
    p, s = out / "p.parquet", out / "s.json"
    argv = ["replay", str(drive), "--model", "rigid,so3", "--workers", "0", "--quiet"]
    assert main([*argv, "--prescription-out", str(p), "--summary", str(s)]) == EXIT_OK
    return p, json.loads(s.read_text())


def test_prescription_table_columns_and_row_counts(site3_prescribed: tuple[Path, dict[str, Any]]) -> None:
    path, summary = site3_prescribed
    table, record = read_prescriptions(path)
    assert tuple(table.columns) == PRESCRIPTION_COLUMNS
    assert all(table.schema[c.name] == c.dtype for c in PRESCRIPTION_TABLE)
    assert path.with_suffix(".csv").exists()
    info = summary["prescription"]
    assert record is not None and record["prescription"]["models"] == list(MODELS)
    # every (slice, distance) the INS covers, every model, every section
    pairs = info["slices"] * len(DISTANCES) - info["arrivals_outside_ins"]
    assert table.height == pairs * len(MODELS) * len(DEFAULT_SECTIONS)
    assert info["prescriptions"] == pairs * len(MODELS)
    per = table.group_by(["row_start_m", "distance_m"]).agg(pl.len().alias("n"), pl.col("model").n_unique())
    assert set(per["n"].to_list()) == {len(MODELS) * len(DEFAULT_SECTIONS)}
    assert bool((table["row_end_m"] - table["row_start_m"] - 0.25).abs().max() < 1e-9)  # type: ignore[operator]
    threshold = record["prescription"]["rate_table"]["density_pts_m2"][0]
    assert bool(((table["rate_pct"] > 0) == (table["density_pts_m2"] >= threshold)).all())
    # the nozzle arrives later the farther it is behind the sensor
    t = table.filter((pl.col("model") == "none") & (pl.col("section") == 0)).pivot(
        on="distance_m", index="row_start_m", values="t_arrive_ns"
    )
    both = t.drop_nulls()
    assert both.height > 0 and bool((both["4.88"] > both["2.44"]).all())


def test_prescriptions_read_back_as_records(site3_prescribed: tuple[Path, dict[str, Any]]) -> None:
    table, _ = read_prescriptions(site3_prescribed[0])
    records = prescriptions_of(table)
    assert len(records) == table.height // len(DEFAULT_SECTIONS)
    first = records[0]
    rows = table.filter(
        (pl.col("row_start_m") == first.row_start_m)
        & (pl.col("distance_m") == first.distance_m)
        & (pl.col("model") == first.model)
    ).sort("section")
    assert [s.rate_pct for s in first.sections] == rows["rate_pct"].to_list()
    assert round(first.t_arrive_s * 1e9) == rows["t_arrive_ns"][0]


def test_summary_spray_scores_rigid_beats_none_on_the_slope(
    site3_prescribed: tuple[Path, dict[str, Any]],
) -> None:
    spray = {(s["model"], s["distance_m"]): s for s in site3_prescribed[1]["spray"]}
    assert set(spray) == {(m, d) for m in MODELS for d in DISTANCES}
    for s in spray.values():
        assert 0.0 <= s["spray_on_canopy_pct"] <= 100.0 and 0.0 <= s["spray_on_air_pct"] <= 100.0
        assert s["canopy_cells"] > 0 and s["sprayed_cells"] > 0
    far_rigid, far_none = spray[("rigid", 7.32)], spray[("none", 7.32)]
    assert far_rigid["spray_on_canopy_pct"] > far_none["spray_on_canopy_pct"]
    assert far_rigid["spray_on_air_pct"] < far_none["spray_on_air_pct"]


def test_a_file_that_is_no_prescription_table_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "x.parquet"
    pl.DataFrame({"a": [1]}).write_parquet(bad)
    with pytest.raises(PrescriptionFileError, match="no column"):
        read_prescriptions(bad)
    with pytest.raises(PrescriptionFileError, match="not a readable"):
        read_prescriptions(tmp_path / "missing.parquet")


class _Recorder:
    """A stage that only counts what it is given."""

    def __init__(self) -> None:
        self.bands: list[int] = []
        self.finished = 0

    def add(self, band: BandScan, timeline: InsTimeline) -> None:
        self.bands.append(band.index)

    def finish(self, timeline: InsTimeline) -> None:
        self.finished += 1


def test_run_replay_hands_every_band_scan_to_its_stages(sim_cache: Path) -> None:
    drive = sim_drive(sim_cache, "site1")
    seen, stage = _Recorder(), PrescriptionStage(PrescriptionConfig())
    out = run_replay(drive, ReplayConfig(workers=0), stages=(seen, stage))
    assert seen.finished == 1 and len(seen.bands) > 0.9 * out.stats.scans
    assert seen.bands == sorted(seen.bands)
    assert stage.prescriptions and not stage.scores()  # no truth given: prescriptions, no scores
    assert np.isfinite([p.t_arrive_s for p in stage.prescriptions]).all()


def test_the_documented_columns_are_the_tables() -> None:
    """docs/prescription.md's column table is the one in replay/prescription_out.py, row for row."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "prescription.md").read_text()
    table = doc.split("| column | type | unit | meaning |", 1)[1].split("\n\n", 1)[0]
    rows = [line.split("|") for line in table.splitlines() if line.startswith("| `")]
    listed = {r[1].strip().strip("`"): (r[3].strip(), r[4].strip()) for r in rows}
    assert list(listed) == list(PRESCRIPTION_COLUMNS)
    for c in PRESCRIPTION_TABLE:
        assert listed[c.name] == (c.unit or "-", c.meaning), c.name


def test_mount_height_comes_from_the_simulation_record(sim_cache: Path) -> None:
    from dataclasses import replace

    from replay.prescription_stage import mount_height
    from replay.source import DriveSource

    info = DriveSource.open(sim_drive(sim_cache, "site1")).info
    assert mount_height(info) == pytest.approx(1.70)
    assert mount_height(replace(info, metadata={})) == 1.70  # no record: the default


def test_a_score_without_cells_is_null_in_the_summary() -> None:
    from canopycorr.prescription import spray_score
    from replay.prescription_stage import score_entry

    entry = score_entry("rigid", 2.44, spray_score(np.zeros((3, 6), bool), np.zeros((3, 6), bool)), 3)
    assert entry["spray_on_canopy_pct"] is None and entry["spray_on_air_pct"] is None
    assert json.loads(json.dumps(entry)) == entry


def test_predicted_poses_are_what_live_would_send(sim_cache: Path) -> None:
    """The predicted twin: each pose from the two INS samples before the prescription is due,
    within a few mm and hundredths of a degree of the pose at the arrival on the simulated drive."""
    from replay.cli import PRESCRIPTION_POSES
    from replay.prescription_stage import POSE_PREDICTED, POSES, predicted_pose

    assert PRESCRIPTION_POSES == POSES
    from replay.ins import build_timeline
    from replay.source import DriveSource

    ins = DriveSource.open(sim_drive(sim_cache, "site1")).times().ins
    assert ins is not None
    timeline = build_timeline(ins)
    t = float(timeline.time_at_distance(5.0))
    got = predicted_pose(timeline, t, 0.1)
    assert got is not None
    pose, newest = got
    assert newest <= t - 0.1 < newest + 0.021  # the newest 50 Hz sample before the pose is due
    actual = timeline.pose_at(t)
    assert np.linalg.norm(pose.translation - actual.translation) < 0.01
    angle = np.degrees(np.arccos(np.clip((np.trace(pose.rotation.T @ actual.rotation) - 1) / 2, -1, 1)))
    assert angle < 0.2
    assert predicted_pose(timeline, timeline.t_start + 0.01, 0.1) is None
    with pytest.raises(Exception, match="prescription pose"):
        PrescriptionStage(PrescriptionConfig(), pose="bogus")
    assert POSE_PREDICTED in POSES


def test_prescription_options_without_the_output_are_refused(
    sim_cache: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import argparse

    from replay.cli import EXIT_BAD_INPUT, PRESCRIPTION_OPTIONS
    from replay.prescription_options import add_prescription_options

    p = argparse.ArgumentParser()
    add_prescription_options(p)
    assert tuple(a.option_strings[0] for a in p._actions if a.dest != "help") == PRESCRIPTION_OPTIONS
    drive = str(sim_drive(sim_cache, "site1"))
    assert (
        main(["replay", drive, "--rate-table", "10:50", "--prescription-pose", "predicted"]) == EXIT_BAD_INPUT
    )
    err = capsys.readouterr().err
    assert "--rate-table, --prescription-pose: only with --prescription-out" in err


def test_a_block_holds_the_prescriptions_as_they_were() -> None:
    from canopycorr.prescription import Prescription, SectionRate
    from replay.prescription_out import PrescriptionBlock, prescription_table

    secs = (SectionRate(0.5, 1.0, 30.0, 1200.0), SectionRate(1.0, 1.5, 0.0, 10.0))
    other = (SectionRate(0.5, 1.0, 0.0, 10.0), SectionRate(1.0, 1.5, 30.0, 1200.0))
    made = [
        Prescription(1.0, 1.25, 2.44, "none", 10.5, 10.48, secs),
        Prescription(1.0, 1.25, 2.44, "rigid", 10.5, 10.48, other),
    ]
    block = PrescriptionBlock.of(made, np.array([[1500.0, 0.0], [1500.0, 0.0]]))
    assert block.records()[1].sections[0].rate_pct == 0.0
    both = PrescriptionBlock.concat([block, PrescriptionBlock.of(made[:1])])
    assert len(both) == 3 and both.records()[:2] == block.records() and both.records()[2] == made[0]
    table = both.table()
    assert table.height == 6 and table["true_density_pts_m2"].null_count() == 2
    plain = prescription_table(made)
    assert plain["true_density_pts_m2"].null_count() == 4
    assert prescriptions_of(plain) == sorted(made, key=lambda p: p.model)
    assert prescription_table([]).height == 0


def test_pose_times_are_ins_samples_around_the_arrival(site3_prescribed: tuple[Path, dict[str, Any]]) -> None:
    table, _ = read_prescriptions(site3_prescribed[0])
    lag = (table["pose_time_ns"] - table["t_arrive_ns"]).to_numpy()
    assert lag.min() >= 0 and lag.max() <= 20_000_000  # the 50 Hz sample at or after the arrival


def test_a_run_without_prescriptions_says_why() -> None:
    from replay.prescription_run import PrescriptionFiles

    empty = PrescriptionFiles(rows=0, slices=0, prescriptions=0, spray=(), notes=(), paths=None)
    lines = empty.report()
    assert lines[0] == "prescriptions: 0 for 0 slices, 0 rows"
    assert "a drive without INS" in lines[1]
    made = PrescriptionFiles(rows=6, slices=1, prescriptions=1, spray=(), notes=(), paths=None)
    assert made.report() == ["prescriptions: 1 for 1 slices, 6 rows"]
