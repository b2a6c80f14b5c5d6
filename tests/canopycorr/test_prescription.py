"""Tests of the prescription library: section binning, the rate table, pose prediction, the score."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from canopycorr.correction import MODEL_RIGID, Pose
from canopycorr.errors import ConfigError
from canopycorr.frames import nozzle_lever_arm
from canopycorr.prescription import (
    DEFAULT_RATE_TABLE,
    DEFAULT_SECTIONS,
    MODEL_NONE,
    PRESCRIPTION_MODELS,
    RateTable,
    Section,
    carry_to_nozzle,
    part_transforms,
    predict_pose,
    section_densities,
    section_rates,
    sections_from_edges,
    spray_score,
)

TABLE = RateTable((20.0, 80.0, 200.0), (30.0, 60.0, 100.0))


def test_default_sections_are_six_of_half_a_metre() -> None:
    assert tuple(Section(0.5 + 0.5 * k, 1.0 + 0.5 * k) for k in range(6)) == DEFAULT_SECTIONS


def test_section_binning_exact() -> None:
    heights = [0.4, 0.5, 0.99, 1.0, 3.49, 3.5, 3.6, -1.0]
    dens = section_densities(heights, 0.25, DEFAULT_SECTIONS)
    # face 0.25 m x 0.5 m = 0.125 m2: one point is 8 points per m2
    assert dens.tolist() == [16.0, 8.0, 0.0, 0.0, 0.0, 8.0]


def test_sections_with_a_gap_count_nothing_in_it() -> None:
    secs = (Section(0.5, 1.0), Section(2.0, 3.0))
    assert section_densities([0.7, 1.5, 2.5, 2.9], 0.5, secs).tolist() == [4.0, 4.0]


def test_rate_lookup_exact() -> None:
    got = TABLE.rates([0.0, 19.999, 20.0, 79.9, 80.0, 199.0, 200.0, 1e9])
    assert got.tolist() == [0.0, 0.0, 30.0, 30.0, 60.0, 60.0, 100.0, 100.0]
    assert TABLE.rates(np.zeros((2, 3))).shape == (2, 3)


def test_section_rates_carry_density_and_rate() -> None:
    heights = np.r_[np.full(3, 0.6), np.full(10, 1.2), np.full(30, 3.1)]  # 24, 80, 240 pts/m2
    out = section_rates(heights, 0.25, DEFAULT_SECTIONS, TABLE)
    assert [(s.z_min_m, s.z_max_m) for s in out] == [(s.z_min_m, s.z_max_m) for s in DEFAULT_SECTIONS]
    assert [s.density_pts_m2 for s in out] == [24.0, 80.0, 0.0, 0.0, 0.0, 240.0]
    assert [s.rate_pct for s in out] == [30.0, 60.0, 0.0, 0.0, 0.0, 100.0]


@pytest.mark.parametrize(
    ("densities", "rates"),
    [
        ((), ()),
        ((10.0, 5.0), (30.0, 60.0)),
        ((10.0,), (0.0,)),
        ((10.0, 20.0), (60.0, 30.0)),
        ((1.0,), (101.0,)),
    ],
)
def test_rate_table_refuses_bad_tables(densities: tuple[float, ...], rates: tuple[float, ...]) -> None:
    with pytest.raises(ConfigError, match="rate table"):
        RateTable(densities, rates)


def test_sections_refuse_bad_edges() -> None:
    with pytest.raises(ConfigError, match="edges"):
        sections_from_edges([1.0, 1.0, 2.0])
    with pytest.raises(ConfigError, match="overlap"):
        section_densities([1.0], 0.25, (Section(0.5, 1.5), Section(1.0, 2.0)))


@given(st.lists(st.floats(0.0, 1e4, allow_nan=False), min_size=2, max_size=40))
def test_rate_is_monotone_in_density(values: list[float]) -> None:
    d = np.sort(np.asarray(values))
    r = DEFAULT_RATE_TABLE.rates(d)
    assert np.all(np.diff(r) >= 0)
    assert np.all((r == 0) == (d < DEFAULT_RATE_TABLE.canopy_threshold_pts_m2))


@given(arrays(np.float64, st.integers(0, 200), elements=st.floats(-1.0, 5.0, allow_nan=False)))
def test_every_height_inside_the_sections_is_counted_once(heights: np.ndarray) -> None:
    dens = section_densities(heights, 0.25, DEFAULT_SECTIONS)
    counts = dens * 0.25 * 0.5
    inside = np.count_nonzero((heights >= 0.5) & (heights < 3.5))
    assert np.isclose(counts.sum(), inside)


def _constant_rate_samples(
    w: np.ndarray, v: np.ndarray, ts: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r0 = Rotation.from_euler("xyz", [3.0, -4.0, 130.0], degrees=True).as_matrix()
    rot = np.stack([r0 @ Rotation.from_rotvec(w * t).as_matrix() for t in ts])
    pos = np.stack([np.array([5.0, -6.0, 190.0]) + v * t for t in ts])
    return r0, rot, pos


vectors = arrays(np.float64, 3, elements=st.floats(-0.5, 0.5, allow_nan=False))


@settings(max_examples=50)
@given(vectors, vectors, st.floats(-1.0, 3.0, allow_nan=False), st.sampled_from([2, 3, 4, 10]))
def test_predict_pose_is_exact_on_constant_rates(
    w: np.ndarray, v: np.ndarray, t_query: float, window: int
) -> None:
    ts = np.array([0.0, 0.02, 0.04, 0.06])
    r0, rot, pos = _constant_rate_samples(w, v, ts)
    pose = predict_pose(ts, rot, pos, t_query, window=window)
    expected = r0 @ Rotation.from_rotvec(w * t_query).as_matrix()
    assert pose.time_s == t_query
    np.testing.assert_allclose(pose.rotation, expected, atol=1e-9)
    np.testing.assert_allclose(pose.translation, np.array([5.0, -6.0, 190.0]) + v * t_query, atol=1e-9)


def test_predict_pose_at_the_newest_sample_is_that_sample() -> None:
    ts = np.array([10.0, 10.02])
    _, rot, pos = _constant_rate_samples(np.array([0.1, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), ts)
    pose = predict_pose(ts, rot, pos, 10.02)
    np.testing.assert_allclose(pose.rotation, rot[-1], atol=1e-12)
    np.testing.assert_array_equal(pose.translation, pos[-1])


def test_a_wider_window_averages_the_noise_of_the_samples() -> None:
    rng = np.random.default_rng(3)
    ts = np.arange(10) * 0.02
    _, rot, pos = _constant_rate_samples(np.zeros(3), np.array([1.25, 0.0, 0.0]), ts)
    pos = pos + rng.normal(0.0, 0.005, pos.shape)  # 5 mm of noise on every fix
    truth = np.array([5.0, -6.0, 190.0]) + np.array([1.25, 0.0, 0.0]) * 0.3
    two = np.linalg.norm(predict_pose(ts, rot, pos, 0.3).translation - truth)
    ten = np.linalg.norm(predict_pose(ts, rot, pos, 0.3, window=10).translation - truth)
    assert ten < two / 2
    with pytest.raises(ConfigError, match="window"):
        predict_pose(ts, rot, pos, 0.3, window=1)


def test_predict_pose_refuses_one_sample_and_repeated_times() -> None:
    with pytest.raises(ConfigError, match="k >= 2"):
        predict_pose([0.0], np.eye(3)[None], np.zeros((1, 3)), 1.0)
    with pytest.raises(ConfigError, match="increase"):
        predict_pose([0.0, 0.0], np.stack([np.eye(3)] * 2), np.zeros((2, 3)), 1.0)


def test_spray_score_exact() -> None:
    sprayed = np.array([[True, True, False], [False, True, True]])
    canopy = np.array([[True, False, False], [True, True, True]])
    s = spray_score(sprayed, canopy)
    assert (s.canopy_cells, s.sprayed_cells) == (4, 4)
    assert s.on_canopy_pct == 75.0  # 3 of the 4 canopy cells sprayed
    assert s.on_air_pct == 25.0  # 1 of the 4 sprayed cells holds no canopy


def test_spray_score_without_cells_is_nan() -> None:
    s = spray_score(np.zeros((2, 6), bool), np.zeros((2, 6), bool))
    assert math.isnan(s.on_canopy_pct) and math.isnan(s.on_air_pct)
    with pytest.raises(ConfigError, match="shape"):
        spray_score(np.zeros((2, 6), bool), np.zeros((3, 6), bool))


bool_grids = st.integers(1, 12).flatmap(
    lambda n: st.tuples(arrays(np.bool_, (n, 6)), arrays(np.bool_, (n, 6)))
)


@given(bool_grids)
def test_spray_score_bounds(grids: tuple[np.ndarray, np.ndarray]) -> None:
    sprayed, canopy = grids
    s = spray_score(sprayed, canopy)
    for v in (s.on_canopy_pct, s.on_air_pct):
        assert math.isnan(v) or 0.0 <= v <= 100.0
    if s.canopy_cells:
        assert spray_score(canopy, canopy).on_canopy_pct == 100.0
        assert spray_score(canopy, canopy).on_air_pct == 0.0
        assert spray_score(np.ones_like(canopy), canopy).on_canopy_pct == 100.0


def test_none_model_keeps_body_points_and_rigid_agrees_on_level_ground() -> None:
    pts = np.array([[0.3, -2.5, 0.4], [-0.6, -3.0, 1.2]])
    sense = Pose.from_attitude(0.0, 0.0, 0.0, 90.0, (0.0, 0.0, 0.0))  # heading east: x is east
    spray = Pose.from_attitude(2.0, 0.0, 0.0, 90.0, (2.44, 0.0, 0.0))  # nozzle now where sensor was
    nozzle = nozzle_lever_arm(2.44)
    np.testing.assert_array_equal(carry_to_nozzle(MODEL_NONE, pts, sense, spray, nozzle), pts)
    np.testing.assert_allclose(carry_to_nozzle(MODEL_RIGID, pts, sense, spray, nozzle), pts, atol=1e-12)
    with pytest.raises(ConfigError, match="unknown prescription model"):
        carry_to_nozzle("bogus", pts, sense, spray, nozzle)


attitudes = st.tuples(
    st.floats(-15.0, 15.0, allow_nan=False), st.floats(-15.0, 15.0, allow_nan=False), st.floats(0.0, 359.9)
)


@settings(max_examples=40)
@given(st.lists(attitudes, min_size=1, max_size=5), attitudes, st.sampled_from(PRESCRIPTION_MODELS))
def test_part_transforms_are_carry_to_nozzle_on_arrays(
    senses: list[tuple[float, float, float]], spray_att: tuple[float, float, float], model: str
) -> None:
    rng = np.random.default_rng(len(senses))
    poses = [Pose.from_attitude(k * 0.2, *a, rng.normal(0.0, 3.0, 3)) for k, a in enumerate(senses)]
    spray = Pose.from_attitude(5.0, *spray_att, rng.normal(0.0, 3.0, 3))
    nozzle = nozzle_lever_arm(4.88, 0.1, -0.2)
    rot, trans = part_transforms(
        model, np.stack([p.rotation for p in poses]), np.stack([p.translation for p in poses]), spray, nozzle
    )
    pts = rng.normal(0.0, 2.0, (7, 3))
    for k, pose in enumerate(poses):
        expected = carry_to_nozzle(model, pts, pose, spray, nozzle)
        np.testing.assert_allclose(pts @ rot[k].T + trans[k], expected, atol=1e-9)
