"""Tests of one slice's prescription and of the prescription options."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from canopycorr import prescription as lib
from canopycorr.correction import MODEL_NAMES, Pose
from replay.errors import ReplayInputError
from replay.prescribe import PrescriptionConfig, prescribe_slice
from replay.prescription_options import (
    DEFAULT_LEAD_HELP_MS,
    DEFAULT_RATE_TABLE_HELP,
    DEFAULT_SECTIONS_HELP,
    DEFAULT_SLICE_HELP_M,
    add_prescription_options,
    parse_rate_table,
    parse_sections,
    prescription_config_from_args,
)
from replay.slices import SliceAccumulator, SliceCloud, SlicePart
from tests.replay.slice_fixtures import band_at, level_timeline

CONFIG = PrescriptionConfig(
    models=("none", *MODEL_NAMES), table=lib.RateTable((20.0, 80.0, 200.0), (30.0, 60.0, 100.0))
)


def test_prescribe_slice_exact_on_a_known_cloud() -> None:
    sense = Pose.from_attitude(0.0, 0.0, 0.0, 90.0, (0.0, 0.0, 0.0))
    # 3 points at 0.6 m, 10 at 1.2 m above ground (base_link 1.70 m up): 24 and 80 points per m2
    z = np.r_[np.full(3, 0.6), np.full(10, 1.2)] - 1.70
    pts = np.stack([np.zeros_like(z), np.full_like(z, -2.5), z], -1)
    cloud = SliceCloud(4, 1.0, 1.25, (SlicePart(sense, pts, np.zeros_like(z)),))
    spray = Pose.from_attitude(2.0, 0.0, 0.0, 90.0, (3.44, 0.0, 0.0))
    for model in CONFIG.models:
        p = prescribe_slice(cloud, 2.44, model, spray, 2.0, CONFIG)
        assert (p.row_start_m, p.row_end_m, p.distance_m, p.model, p.t_arrive_s) == (
            1.0,
            1.25,
            2.44,
            model,
            2.0,
        )
        assert p.pose_time_s == 2.0
        assert [s.rate_pct for s in p.sections] == [30.0, 60.0, 0.0, 0.0, 0.0, 0.0]
        assert [s.density_pts_m2 for s in p.sections] == pytest.approx([24.0, 80.0, 0, 0, 0, 0])
    assert prescribe_slice(cloud, 2.44, "none", spray, 2.0, CONFIG, pose_time_s=1.98).pose_time_s == 1.98


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([2.44, 4.88, 7.32]))
def test_none_and_rigid_agree_on_a_level_constant_velocity_drive(seed: int, distance: float) -> None:
    rng = np.random.default_rng(seed)
    timeline = level_timeline()
    acc = SliceAccumulator(0.25)
    clouds = [c for i in range(20) for c in acc.add(band_at(i, timeline, rng), timeline)]
    assert clouds
    for cloud in clouds:
        t_arrive = float(timeline.time_at_distance(cloud.row_start_m + distance))
        pose = timeline.pose_at(t_arrive)
        by_model = {m: prescribe_slice(cloud, distance, m, pose, t_arrive, CONFIG) for m in CONFIG.models}
        rates = {m: [s.rate_pct for s in p.sections] for m, p in by_model.items()}
        dens = {m: [s.density_pts_m2 for s in p.sections] for m, p in by_model.items()}
        assert rates["rigid"] == rates["none"] == rates["so3"] == rates["paper"]
        assert dens["rigid"] == dens["none"]


def test_config_refuses_bad_values() -> None:
    with pytest.raises(ReplayInputError, match="--slice"):
        PrescriptionConfig(slice_m=0.0)
    with pytest.raises(ReplayInputError, match="models"):
        PrescriptionConfig(models=("none", "bogus"))
    with pytest.raises(ReplayInputError, match="--lead-ms"):
        PrescriptionConfig(lead_s=-0.1)


def test_option_defaults_are_the_librarys() -> None:
    assert DEFAULT_SLICE_HELP_M == lib.DEFAULT_SLICE_M
    assert DEFAULT_LEAD_HELP_MS == lib.DEFAULT_LEAD_S * 1000.0
    assert lib.sections_from_edges(parse_sections(DEFAULT_SECTIONS_HELP)) == lib.DEFAULT_SECTIONS
    pairs = parse_rate_table(DEFAULT_RATE_TABLE_HELP)
    assert lib.RateTable(*map(tuple, zip(*pairs, strict=True))) == lib.DEFAULT_RATE_TABLE


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_prescription_options(p)
    return p


def test_options_to_config() -> None:
    args = _parser().parse_args(
        ["--slice", "0.5", "--sections", "0.5,2,3.5", "--rate-table", "10:50,40:100", "--lead-ms", "150"]
    )
    c = prescription_config_from_args(args, distances_m=[2.44], models=["rigid", "so3"])
    assert c.slice_m == 0.5
    assert c.sections == (lib.Section(0.5, 2.0), lib.Section(2.0, 3.5))
    assert c.table == lib.RateTable((10.0, 40.0), (50.0, 100.0))
    assert c.lead_s == pytest.approx(0.15)
    assert c.models == ("none", "rigid", "so3") and c.distances_m == (2.44,)
    default = prescription_config_from_args(_parser().parse_args([]), distances_m=[2.44], models=["rigid"])
    assert default == PrescriptionConfig(distances_m=(2.44,), models=("none", "rigid"))


@pytest.mark.parametrize(
    "argv",
    [["--sections", "1,0.5"], ["--sections", "x"], ["--rate-table", "20"], ["--rate-table", "a:b"]],
)
def test_bad_options_are_usage_errors(argv: list[str]) -> None:
    with pytest.raises(SystemExit):
        _parser().parse_args(argv)


def test_a_bad_rate_table_names_the_option() -> None:
    args = _parser().parse_args(["--rate-table", "40:30,20:60"])
    with pytest.raises(ReplayInputError, match="--rate-table"):
        prescription_config_from_args(args, distances_m=[2.44], models=["rigid"])


def test_every_option_help_gives_unit_and_default() -> None:
    helps = {a.dest: a.help or "" for a in _parser()._actions if a.dest != "help"}
    for dest, text in helps.items():
        assert "default" in text, dest
        assert any(u in text for u in ("metres", "milliseconds", "%")), dest
