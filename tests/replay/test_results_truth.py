"""The results table's columns and provenance, off-target against the truth, and its checks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow.parquet as pq
import pytest
from replay_fixtures import sim_drive

from canopycorr import __version__
from replay.check import check_drive, check_results, load_golden
from replay.cli import EXIT_BAD_INPUT, EXIT_DRIFT, EXIT_OK, main
from replay.drive_id import drive_identity, same_drive
from replay.engine import ReplayConfig
from replay.errors import ReplayError
from replay.results import COLUMNS, METADATA_KEY, TABLE, read_results
from replay.run import replay_drive
from replay.truth import score, true_outline

GOLDEN = Path(__file__).resolve().parents[2] / "replay" / "golden"


def _square(x0: float, z0: float, n: int = 11) -> np.ndarray:
    """Points filling the unit square at (x0, z0) in the x-z plane (y = 0)."""
    g = np.linspace(0.0, 1.0, n)
    xx, zz = np.meshgrid(g, g)
    return np.column_stack([xx.ravel() + x0, np.zeros(xx.size), zz.ravel() + z0])


def test_offtarget_against_the_truth_is_exact_on_shifted_squares() -> None:
    """Scanned square, true canopy moved 0.25 m forward, prediction moved 0.2 m: the shares of
    each outline outside the true one are the shifts (25 % and 5 %), the errors the distances."""
    scanned, true, predicted = _square(0.0, 0.0), _square(0.25, 0.0), _square(0.2, 0.0)
    outline = true_outline(true, 0.0, None)
    assert outline is not None
    s = score(
        scanned,
        predicted,
        true_outline(scanned, 0.0, None),  # type: ignore[arg-type]
        true_outline(predicted, 0.0, None),  # type: ignore[arg-type]
        true,
        outline,
    )
    assert s.offtarget_uncorrected_pct == pytest.approx(25.0, abs=1e-9)
    assert s.offtarget_residual_pct == pytest.approx(5.0, abs=1e-9)
    assert s.error_uncorrected_m == pytest.approx(0.25, abs=1e-12)
    assert s.error_corrected_m == pytest.approx(0.05, abs=1e-12)
    perfect = score(scanned, true, outline, outline, true, outline)
    assert perfect.offtarget_residual_pct == pytest.approx(0.0, abs=1e-9) and perfect.error_corrected_m == 0.0


def test_degenerate_true_canopy_is_not_scored() -> None:
    line = np.column_stack([np.linspace(0, 1, 5), np.zeros(5), np.zeros(5)])
    assert true_outline(line, 0.5, None) is None


@pytest.fixture(scope="module")
def site3_replay(sim_cache: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """The short site3 drive replayed with every model to a results file and a summary."""
    drive = sim_drive(sim_cache, "site3")
    out = tmp_path_factory.mktemp("results")
    res, summ = out / "r.parquet", out / "s.json"
    config = ReplayConfig(models=("paper", "so3", "rigid"), workers=0)
    replay_drive(drive, config, results=res, summary=summ, progress=False)
    return drive, res, summ


def test_results_table_columns_types_and_metadata(site3_replay: tuple[Path, Path, Path]) -> None:
    drive, res, summ = site3_replay
    table, record = read_results(res)
    assert tuple(table.columns) == COLUMNS
    assert table.schema["t_ref"] == pl.Datetime("ns", "UTC") and table.schema["t_spray"] == pl.Datetime(
        "ns", "UTC"
    )
    assert all(table.schema[c.name] == c.dtype for c in TABLE)
    assert bool((table["t_spray"] > table["t_ref"]).all())
    # Trees numbered along the row: their place along the track grows with their number.
    rows = table.group_by("tree_id").agg(pl.col("tree_row_m").first()).sort("tree_id")["tree_row_m"]
    assert bool((rows.diff().drop_nulls() > 0).all())
    assert table["tree_lat_deg"].null_count() == 0 and table["tree_lat_deg"].is_between(-90, 90).all()
    # Absolute attitudes and their changes agree (pitch: no wrap on the slope).
    d_pitch = table["pitch_spray_deg"] - table["pitch_ref_deg"]
    assert np.allclose(d_pitch.to_numpy(), table["d_pitch_deg"].to_numpy(), atol=1e-9)
    assert record is not None
    assert record["software"]["version"] == __version__
    assert record["replay"]["models"] == ["paper", "so3", "rigid"]
    assert record["replay"]["distances_m"] == [2.44, 4.88, 7.32]
    assert same_drive(record["drive"], drive_identity(drive))
    raw = pq.read_metadata(res).metadata[METADATA_KEY.encode()]
    assert json.loads(raw) == record
    summary = json.loads(summ.read_text())
    assert summary["software"] == record["software"] and summary["replay"] == record["replay"]
    csv = res.with_suffix(".csv").read_text().splitlines()
    assert csv[0].split(",")[:3] == ["tree_id", "t_ref", "t_spray"]
    t_ref = csv[1].split(",")[1]
    assert t_ref.endswith("Z") and "T" in t_ref and len(t_ref) == len("2021-05-20T14:30:03.102310144Z")


def test_rigid_leaves_a_fifth_of_the_uncorrected_offtarget(site3_replay: tuple[Path, Path, Path]) -> None:
    _, _, summ = site3_replay
    models = json.loads(summ.read_text())["models"]
    unc = models["rigid"]["mean_offtarget_uncorrected_pct"]
    assert unc > 5.0  # the slope moves the canopy: there is something to correct
    assert models["rigid"]["mean_offtarget_residual_pct"] * 5 <= unc
    assert models["so3"]["mean_offtarget_residual_pct"] < unc
    # The uncorrected figure does not depend on the model.
    assert models["paper"]["mean_offtarget_uncorrected_pct"] == pytest.approx(unc, abs=1e-12)


def test_check_reads_a_results_file_and_its_settings(
    site3_replay: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    _, res, _ = site3_replay
    golden = GOLDEN / "sim_site3.json"
    result = check_results(res, golden)
    assert result.settings == () and not result.drifts and result.rows == len(load_golden(golden)["rows"])
    assert result.drive_note is None
    # A golden file made with other distances: the settings are named, no value is compared.
    doc = json.loads(golden.read_text())
    doc["replay"]["distances_m"] = [2.44, 4.88]
    other = tmp_path / "other.json"
    other.write_text(json.dumps(doc))
    differ = check_results(res, other)
    assert differ.settings == (
        "distances_m: golden file was made with 2.44,4.88, this replay uses 2.44,4.88,7.32",
    )


def test_check_names_differing_settings_before_replaying(
    sim_cache: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    drive = sim_drive(sim_cache, "site3")
    golden = GOLDEN / "sim_site3.json"
    code = main(["check", str(drive), "--golden", str(golden), "--distances", "2.44,4.88", "--workers", "0"])
    out = capsys.readouterr().out
    assert code == EXIT_DRIFT
    assert (
        "settings differ" in out
        and "golden file was made with 2.44,4.88,7.32, this replay uses 2.44,4.88" in out
    )
    assert "drifted" not in out


def test_check_update_takes_the_replay_options(sim_cache: Path, tmp_path: Path) -> None:
    drive = sim_drive(sim_cache, "site1")
    golden = tmp_path / "g.json"
    code = main(
        [
            "check",
            str(drive),
            "--golden",
            str(golden),
            "--update",
            "--model",
            "so3",
            "--distances",
            "2.44",
            "--workers",
            "0",
        ]
    )
    assert code == EXIT_OK
    doc = load_golden(golden)
    assert doc["replay"]["models"] == ["so3"] and doc["replay"]["distances_m"] == [2.44]
    assert {r["model"] for r in doc["rows"]} == {"so3"} and {r["distance_m"] for r in doc["rows"]} == {2.44}
    assert same_drive(doc["drive"]["identity"], drive_identity(drive))
    assert not check_drive(drive, golden, workers=0).drifts  # and it checks against itself


@pytest.mark.parametrize(
    ("option", "value", "named"),
    [
        ("--distances", "244", "(0, 20]"),
        ("--distances", "2.44,2.44", "twice"),
        ("--boundary-thin", "3", "--boundary-thin"),
        ("--workers", "1000", "--workers"),
        ("--start", "nan", "--start"),
    ],
)
def test_implausible_replay_options_are_one_line(
    option: str, value: str, named: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["replay", str(tmp_path / "any.mcap"), "--quiet", option, value])
    err = capsys.readouterr().err.strip()
    assert code == EXIT_BAD_INPUT
    assert len(err.splitlines()) == 1 and named in err


def test_default_model_is_rigid() -> None:
    assert ReplayConfig().models == ("rigid",)
    with pytest.raises(ReplayError, match="244"):
        ReplayConfig(distances_m=(244.0,))


def test_drive_identity_names_the_messages_not_the_chunks(sim_cache: Path, tmp_path: Path) -> None:
    a = drive_identity(sim_drive(sim_cache, "site1"))
    b = drive_identity(sim_drive(sim_cache, "site2"))
    assert a["digest_of"].startswith("summary") and not same_drive(a, b)
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(sim_drive(sim_cache, "site1").read_bytes()[:100_000])
    whole = drive_identity(torn)
    assert whole["digest_of"].startswith("whole file") and whole["size_bytes"] == 100_000


def test_scans_keep_intensity_and_ring(sim_cache: Path) -> None:
    from replay.reader import iter_scans

    scan = next(s for s in iter_scans(sim_drive(sim_cache, "site1")) if s.points.shape[0])
    assert scan.intensity is not None and scan.ring is not None
    assert scan.intensity.shape == scan.ring.shape == (scan.points.shape[0],)
    assert set(np.unique(scan.ring).tolist()) == set(range(16))  # every laser of the VLP-16
    assert scan.intensity.dtype == np.uint8 and int(scan.intensity.max()) > 0


def test_docs_list_every_column_with_its_unit() -> None:
    """docs/results.md's column table is the one in replay/results.py, row for row."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "results.md").read_text()
    table = doc.split("| column | type | unit | meaning |", 1)[1].split("\n\n", 1)[0]
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    listed = {r.split("|")[1].strip().strip("`"): r.split("|")[3].strip() for r in rows}
    assert [c.name for c in TABLE] == list(listed)
    for c in TABLE:
        assert listed[c.name] == (c.unit or "-"), c.name
