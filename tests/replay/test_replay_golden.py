"""The shipped golden files: simulated and real drives replay to them, and a perturbed model fails."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
from replay_fixtures import (
    NEBULA_BAG,
    PCAPS,
    SIM_SECONDS,
    SIM_SEEDS,
    drive_from_bag,
    drive_from_pcap,
    need,
    sim_drive,
)

import replay.engine as engine
from replay.check import GoldenFileError, check_drive, compare, drift_report, load_golden
from replay.cli import EXIT_DRIFT, main
from replay.drive_id import drive_identity

GOLDEN = Path(engine.__file__).with_name("golden")


@pytest.mark.slow
@pytest.mark.parametrize("site", ["site1", "site2", "site3"])
def test_simulated_drive_matches_its_golden(site: str, sim_cache: Path) -> None:
    golden = GOLDEN / f"sim_{site}.json"
    doc = load_golden(golden)
    assert doc["drive"]["simulated"] == {"site": site, "duration_s": SIM_SECONDS, "seed": SIM_SEEDS[site]}
    assert len(doc["rows"]) >= 9
    result = check_drive(sim_drive(sim_cache, site), golden, workers=0)
    assert not result.drifts, drift_report(result.drifts)


@pytest.mark.realdata
@pytest.mark.parametrize("name", sorted(PCAPS))
def test_real_capture_matches_its_golden(name: str, tmp_path: Path) -> None:
    drive = drive_from_pcap(need(PCAPS[name]), tmp_path / f"{name}.mcap")
    result = check_drive(drive, GOLDEN / f"real_{name}.json", workers=0)
    assert not result.drifts, drift_report(result.drifts)


@pytest.mark.realdata
def test_real_bag_matches_its_golden(tmp_path: Path) -> None:
    drive = drive_from_bag(need(NEBULA_BAG), tmp_path / "nebula.mcap")
    result = check_drive(drive, GOLDEN / "real_nebula_dual.json", workers=0)
    assert not result.drifts, drift_report(result.drifts)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("change", "column"),
    [
        ({"shrink": 0.55}, "area_scanned_m2"),  # boundary shrink factor
        ({"distance_method": "constant_speed"}, "d_pitch_deg"),  # spraying time by the study's constant speed
        ({"ground_max_distance_m": 0.16}, "n_points"),  # MSAC inlier distance
    ],
)
def test_perturbed_model_parameter_fails_the_check(
    change: dict[str, object], column: str, sim_cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    original = engine.pipeline_config
    monkeypatch.setattr(engine, "pipeline_config", lambda config: replace(original(config), **change))
    result = check_drive(sim_drive(sim_cache, "site3"), GOLDEN / "sim_site3.json", workers=0)
    assert result.drifts
    assert column in {d.column for d in result.drifts}
    assert column in drift_report(result.drifts)


def test_cli_check_exits_nonzero_with_a_table(
    sim_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    doc = json.loads((GOLDEN / "sim_site2.json").read_text())
    doc["rows"][0]["offtarget_pct"] += 0.5
    del doc["rows"][1]
    golden = tmp_path / "g.json"
    golden.write_text(json.dumps(doc))
    code = main(["check", str(sim_drive(sim_cache, "site2")), "--golden", str(golden), "--workers", "0"])
    out = capsys.readouterr().out
    assert code == EXIT_DRIFT
    assert "offtarget_pct" in out and "extra" in out and "golden" in out.splitlines()[1]


def test_compare_reports_missing_rows_and_totals() -> None:
    import polars as pl

    from replay.results import COLUMNS

    golden = {"totals": {"scans": 3}, "rows": [dict.fromkeys(COLUMNS, 1.0) | {"model": "paper"}]}
    empty = pl.DataFrame(schema={c: (pl.Utf8 if c == "model" else pl.Float64) for c in COLUMNS})
    drifts = compare(golden, empty, {"scans": 4})
    assert {d.column for d in drifts} == {"scans", "(row)"}


def test_broken_golden_names_the_problem(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"version": 99, "rows": []}))
    with pytest.raises(GoldenFileError, match="not a version 1 golden file"):
        load_golden(bad)
    with pytest.raises(GoldenFileError, match="no such golden file"):
        load_golden(tmp_path / "missing.json")


@pytest.mark.slow
def test_update_keeps_the_drive_record_and_the_settings(sim_cache: Path, tmp_path: Path) -> None:
    shipped = load_golden(GOLDEN / "sim_site3.json")
    copy = tmp_path / "sim_site3.json"
    copy.write_text(json.dumps(shipped))
    result = check_drive(sim_drive(sim_cache, "site3"), copy, update=True, workers=0)
    assert result.updated
    rewritten = load_golden(copy)
    made = {k: v for k, v in rewritten["drive"].items() if k != "identity"}
    assert made == {k: v for k, v in shipped["drive"].items() if k != "identity"}  # how it was made
    assert rewritten["drive"]["identity"] == drive_identity(sim_drive(sim_cache, "site3"))  # which file
    assert rewritten["replay"] == shipped["replay"]
    # the values themselves agree within the check's own tolerance: their last bits depend on the
    # machine's floating-point kernels, which is why check compares with a tolerance
    assert len(rewritten["rows"]) == len(shipped["rows"])
    for new_row, old_row in zip(rewritten["rows"], shipped["rows"], strict=True):
        assert new_row.keys() == old_row.keys()
        for key, value in old_row.items():
            if isinstance(value, float):
                assert new_row[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key
            else:
                assert new_row[key] == value, key


def test_boundary_thinning_is_a_stored_replay_setting() -> None:
    from replay.check import config_from_json, config_to_json
    from replay.engine import ReplayConfig

    thinned = ReplayConfig(boundary_thin_m=0.04)
    assert config_to_json(thinned)["boundary_thin_m"] == 0.04
    assert config_from_json(config_to_json(thinned)).boundary_thin_m == 0.04
    exact = config_to_json(ReplayConfig())
    assert exact["boundary_thin_m"] is None
    del exact["boundary_thin_m"]  # golden files written before the setting existed
    assert config_from_json(exact).boundary_thin_m is None
