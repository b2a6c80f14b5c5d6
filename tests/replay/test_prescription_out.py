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
    assert stage.prescriptions and not stage.cells  # no truth given: prescriptions, no scores
    assert np.isfinite([p.t_arrive_s for p in stage.prescriptions]).all()
