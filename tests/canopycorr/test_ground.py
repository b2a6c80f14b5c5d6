"""ROI crop and MSAC ground plane: exact ROI masks, plane recovery under outliers, the MSAC score."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from canopycorr.errors import ConfigError, EmptyCloudError, InvalidPointsError
from canopycorr.ground import STUDY_ROIS, Roi, fit_ground_msac, remove_ground

coord = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


def _plane_scene(
    n: int, outlier_fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Points on the plane n.p + d = 0 (noise 1 cm) plus uniform outliers; returns pts, truth mask, n, d."""
    rng = np.random.default_rng(seed)
    normal = np.array([0.12, -0.07, 1.0])
    normal /= np.linalg.norm(normal)
    offset = 1.7 * normal[2]  # passes through (0, 0, -1.7)
    n_out = int(n * outlier_fraction)
    n_in = n - n_out
    xy = rng.uniform(-2.0, 2.0, (n_in, 2))
    z = -(offset + normal[0] * xy[:, 0] + normal[1] * xy[:, 1]) / normal[2]
    ground = np.c_[xy, z] + rng.normal(0.0, 0.01, (n_in, 3))
    outliers = rng.uniform([-2.0, -2.0, -1.2], [2.0, 2.0, 2.0], (n_out, 3))
    pts = np.concatenate([ground, outliers])
    truth = np.r_[np.ones(n_in, bool), np.zeros(n_out, bool)]
    return pts, truth, normal, offset


def test_study_rois_are_the_papers() -> None:
    assert STUDY_ROIS["site1"] == Roi((-1.0, 0.5), (4.0, 6.0), (-2.0, 2.0))
    assert STUDY_ROIS["site2"] == Roi((-1.0, 0.0), (2.0, 4.0), (-2.0, 2.0))
    assert STUDY_ROIS["site3"] == Roi((-0.5, 1.0), (-3.75, -1.75), (-2.0, 2.0))


@settings(max_examples=60, deadline=None)
@given(
    pts=arrays(np.float64, st.tuples(st.integers(0, 50), st.just(3)), elements=coord),
    bounds=st.lists(coord, min_size=6, max_size=6),
)
def test_roi_mask_equals_manual_comparison(pts: np.ndarray, bounds: list[float]) -> None:
    lo = [min(bounds[2 * i], bounds[2 * i + 1]) for i in range(3)]
    hi = [max(bounds[2 * i], bounds[2 * i + 1]) + 1e-3 for i in range(3)]
    roi = Roi((lo[0], hi[0]), (lo[1], hi[1]), (lo[2], hi[2]))
    manual = np.array(
        [all(lo[k] <= p[k] <= hi[k] for k in range(3)) for p in pts.tolist()], dtype=bool
    ).reshape(-1)
    np.testing.assert_array_equal(roi.mask(pts), manual)
    np.testing.assert_array_equal(roi.crop(pts), pts[manual])


def test_roi_bounds_are_inclusive_and_validated() -> None:
    roi = Roi((0.0, 1.0), (0.0, 1.0), (0.0, 1.0))
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.0 + 1e-12, 0.5, 0.5], [0.5, -1e-12, 0.5]])
    np.testing.assert_array_equal(roi.mask(pts), [True, True, False, False])
    with pytest.raises(ConfigError, match=r"Roi\.y"):
        Roi((0.0, 1.0), (2.0, 1.0), (0.0, 1.0))
    with pytest.raises(ConfigError, match=r"Roi\.z"):
        Roi((0.0, 1.0), (0.0, 1.0), (0.0, float("nan")))
    with pytest.raises(InvalidPointsError, match=r"shape \(N, 3\)"):
        roi.mask(np.zeros((4, 2)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_msac_recovers_known_plane_with_half_outliers(seed: int) -> None:
    pts, truth, normal, offset = _plane_scene(4000, 0.5, seed)
    fit = fit_ground_msac(pts, seed=seed)
    assert np.degrees(np.arccos(min(1.0, float(fit.normal @ normal)))) < 0.5
    assert fit.offset == pytest.approx(offset, abs=0.01)
    assert np.linalg.norm(fit.normal) == pytest.approx(1.0, abs=1e-12)
    assert fit.normal[2] > 0  # oriented along the reference normal
    # Every true ground point is an inlier; outliers count only when they lie within 0.15 m.
    assert fit.inliers[truth].all()
    dist_true = np.abs(pts @ normal + offset)
    mismatched = np.count_nonzero(fit.inliers != (dist_true <= 0.15))
    assert mismatched <= 0.005 * pts.shape[0]  # only outliers right at the 0.15 m band's edge
    assert fit.rms_residual_m < 0.03


def test_msac_score_is_the_bounded_quadratic_cost() -> None:
    pts, _, _, _ = _plane_scene(2000, 0.4, 5)
    fit = fit_ground_msac(pts, seed=1)
    r = pts @ fit.normal + fit.offset
    assert fit.score == pytest.approx(float(np.minimum(r**2, 0.15**2).sum()), rel=1e-12)
    np.testing.assert_array_equal(fit.inliers, np.abs(r) <= 0.15)
    assert fit.n_inliers == int(fit.inliers.sum())
    # A plane shifted 10 cm keeps almost every inlier (the RANSAC count barely moves) but scores worse.
    # 1200 ground points each pay about 0.1^2 more; the 800 outliers pay T^2 either way.
    shifted = float(np.minimum((r - 0.10) ** 2, 0.15**2).sum())
    assert np.count_nonzero(np.abs(r - 0.10) <= 0.15) >= 0.95 * fit.n_inliers
    assert shifted - fit.score > 0.8 * 1200 * 0.10**2


def test_reference_normal_rejects_a_dominant_wall() -> None:
    rng = np.random.default_rng(3)
    wall = np.c_[rng.normal(0, 0.01, 3000), rng.uniform(-2, 2, 3000), rng.uniform(-1.7, 2, 3000)]
    ground = np.c_[rng.uniform(-2, 2, (1000, 2)), rng.normal(-1.7, 0.01, 1000)]
    fit = fit_ground_msac(np.concatenate([wall, ground]), max_angle_deg=10.0, seed=0)
    assert fit.angle_to_reference_deg < 1.0
    # The wall's foot (z within 0.15 m of the ground) joins the inliers and lifts the refit a little.
    assert fit.offset == pytest.approx(1.7, abs=0.02)
    with pytest.raises(EmptyCloudError, match=r"within 10\.0 deg"):
        fit_ground_msac(wall, max_angle_deg=10.0, iterations=200)


def test_seed_reproduces_and_iterations_cap() -> None:
    pts, _, _, _ = _plane_scene(1500, 0.6, 7)
    a = fit_ground_msac(pts, seed=11)
    b = fit_ground_msac(pts, seed=np.random.default_rng(11))
    assert a.score == b.score
    np.testing.assert_array_equal(a.normal, b.normal)
    full = fit_ground_msac(pts, iterations=100, confidence=1.0, seed=0)
    assert full.iterations == 100
    early = fit_ground_msac(pts, iterations=1000, confidence=0.99, seed=0)
    assert early.iterations < 1000  # adaptive stop at 40% inliers needs ~70 trials


def test_remove_ground_returns_the_complement() -> None:
    pts, truth, _, _ = _plane_scene(3000, 0.5, 9)
    canopy, fit = remove_ground(pts)
    np.testing.assert_array_equal(canopy, pts[~fit.inliers])
    assert canopy.shape[0] + fit.n_inliers == pts.shape[0]
    assert not np.isin(np.flatnonzero(truth), np.flatnonzero(~fit.inliers)).any()


def test_bad_input_names_the_problem() -> None:
    pts, _, _, _ = _plane_scene(100, 0.2, 0)
    bad = pts.copy()
    bad[42, 1] = np.nan
    with pytest.raises(InvalidPointsError, match="first at row 42"):
        fit_ground_msac(bad)
    with pytest.raises(InvalidPointsError, match=r"\(N, 3\)"):
        fit_ground_msac(pts[:, :2])
    with pytest.raises(EmptyCloudError, match="at least 3"):
        remove_ground(pts[:2])
    with pytest.raises(ConfigError, match="max_distance"):
        fit_ground_msac(pts, max_distance=0.0)
    with pytest.raises(ConfigError, match="max_angle_deg"):
        fit_ground_msac(pts, max_angle_deg=120.0)
    with pytest.raises(ConfigError, match="iterations"):
        fit_ground_msac(pts, iterations=0)
    with pytest.raises(ConfigError, match="reference_normal"):
        fit_ground_msac(pts, reference_normal=(0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match="confidence"):
        fit_ground_msac(pts, confidence=1.5)
