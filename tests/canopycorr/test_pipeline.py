"""The per-tree pipeline: one result per model and distance, internal consistency, bad input."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import shapely

from canopycorr.boundary import boundary_polygon, offtarget
from canopycorr.correction import correct_points
from canopycorr.errors import ConfigError, EmptyCloudError, InvalidPointsError, OutOfCoverageError
from canopycorr.frames import nozzle_lever_arm
from canopycorr.ground import Roi
from canopycorr.pipeline import FAST_BOUNDARY_THIN_M, PipelineConfig, TreeFrame, deskew, process_tree
from canopycorr.timeline import InsTimeline

ROI = Roi(x=(-1.0, 1.0), y=(-3.75, -1.25), z=(-2.0, 2.0))


def _frame_points(seed: int = 0, n: int = 6000) -> np.ndarray:
    """Ground 1.7 m below (40%), a canopy 2.5 m to the right, and points outside the ROI."""
    rng = np.random.default_rng(seed)
    n_ground, n_out = int(0.4 * n), int(0.05 * n)
    n_canopy = n - n_ground - n_out
    ground = np.c_[
        rng.uniform(-1, 1, n_ground), rng.uniform(-3.7, -1.3, n_ground), rng.normal(-1.7, 0.02, n_ground)
    ]
    h = rng.uniform(0.4, 3.5, n_canopy)
    r = 0.6 * (1.0 - h / 4.0) * np.sqrt(rng.uniform(0.3, 1.0, n_canopy))
    phi = rng.uniform(-np.pi / 2, np.pi / 2, n_canopy)
    canopy = np.c_[r * np.sin(phi), -2.5 + r * np.cos(phi), -1.7 + h]
    outside = rng.uniform([1.5, 0.0, -2.0], [3.0, 3.0, 2.0], (n_out, 3))
    return np.concatenate([ground, canopy, outside])


def _timeline(*, still: bool = False) -> InsTimeline:
    """10 s at 50 Hz, 1.25 m/s heading 136 deg; rolling attitude unless ``still``."""
    t = np.arange(0.0, 10.0, 0.02)
    roll = np.full_like(t, 2.0) if still else 8.0 + 3.0 * np.sin(0.4 * t)
    pitch = np.full_like(t, 1.0) if still else 10.0 + 4.0 * np.sin(0.3 * t + 0.5)
    yaw = np.full_like(t, 136.0)
    s = 1.25 * t
    pos = np.c_[s * np.sin(np.deg2rad(136.0)), s * np.cos(np.deg2rad(136.0)), np.zeros_like(t)]
    return InsTimeline(t, roll, pitch, yaw, pos)


@pytest.fixture(scope="module")
def results() -> list:
    config = PipelineConfig(roi=ROI, models=("paper", "so3", "rigid"))
    return process_tree(TreeFrame(7, 1.5, _frame_points()), _timeline(), config)


def test_one_result_per_model_and_distance(results: list) -> None:
    assert [(r.model, r.distance_m) for r in results] == [
        (m, d) for m in ("paper", "so3", "rigid") for d in (2.44, 4.88, 7.32)
    ]
    pts = _frame_points()
    for r in results:
        assert r.tree_id == 7 and r.t_ref_s == 1.5
        assert r.n_points_frame == pts.shape[0]
        assert r.n_points_canopy == r.scanned_points.shape[0] == r.corrected_points.shape[0]
        # 300 points lie outside the ROI, 2400 on the ground; the canopy starts 0.4 m above it.
        assert r.n_points_canopy + r.ground.n_inliers == pts.shape[0] - 300
        assert r.ground.n_inliers >= 2400
        assert ROI.mask(r.scanned_points).all()
        assert r.t_spray_s == pytest.approx(1.5 + r.distance_m / 1.25, abs=1e-6)  # straight track


def test_results_are_internally_consistent(results: list) -> None:
    timeline = _timeline()
    grid = results[0].density_before.grid
    for r in results:
        d = timeline.attitude_change(r.t_ref_s, r.t_spray_s)
        assert (r.d_roll_deg, r.d_pitch_deg, r.d_yaw_deg) == pytest.approx(d)
        # The record carries both attitudes; the change is their wrapped difference.
        ref = tuple(float(a) for a in timeline.attitude_at(r.t_ref_s))
        spray = tuple(float(a) for a in timeline.attitude_at(r.t_spray_s))
        assert r.attitude_ref == pytest.approx(ref) and r.attitude_spray == pytest.approx(spray)
        assert r.d_roll_deg == pytest.approx(spray[0] - ref[0]) and r.d_yaw_deg == pytest.approx(
            spray[2] - ref[2]
        )
        assert r.d_pitch_deg != 0.0  # the drive pitches: a change the paper model acts on
        if r.model == "paper":
            expected = correct_points(r.scanned_points, *d)
            np.testing.assert_allclose(r.corrected_points, expected, atol=1e-12)
        change = np.abs(r.corrected_points - r.scanned_points).mean(axis=0)
        assert r.mean_abs_change_m == pytest.approx(tuple(change))
        # One grid for every map of the tree; no point is lost.
        assert r.density_before.grid == grid and r.density_after.grid == grid
        assert r.density_before.counts.sum() == r.density_after.counts.sum() == r.n_points_canopy
        assert r.density_after.n_outside == 0
        assert r.density_before.observed[r.density_before.counts > 0].all()
        ot = offtarget(r.polygon_scanned, r.polygon_corrected)
        assert r.offtarget_pct == pytest.approx(ot.offtarget_pct)
        assert r.area_scanned_m2 == pytest.approx(ot.area_scanned_m2)
        assert r.area_corrected_m2 == pytest.approx(ot.area_corrected_m2)
        assert r.area_intersection_m2 == pytest.approx(ot.area_intersection_m2)
        assert r.polygon_scanned.shape[1] == r.polygon_corrected.shape[1] == 2
        assert r.area_scanned_m2 == pytest.approx(shapely.Polygon(r.polygon_scanned).area)
        assert 0.0 < r.offtarget_pct < 100.0
    # Larger distances bring larger attitude changes here, and more off-target area for the paper model.
    paper = [r for r in results if r.model == "paper"]
    assert paper[0].offtarget_pct < paper[2].offtarget_pct
    # The rigid model: the nozzle (d behind) at spraying time, from the poses at both times.
    for r in (r for r in results if r.model == "rigid"):
        sense, spray = timeline.pose_at(r.t_ref_s), timeline.pose_at(r.t_spray_s)
        world = r.scanned_points @ sense.rotation.T + sense.translation
        expected = (world - spray.translation) @ spray.rotation - nozzle_lever_arm(r.distance_m).translation
        np.testing.assert_allclose(r.corrected_points, expected, atol=1e-9)


def test_no_attitude_change_leaves_the_canopy_in_place() -> None:
    config = PipelineConfig(roi=ROI, models=("paper", "so3"), distances_m=(2.44,))
    for r in process_tree(TreeFrame(0, 1.0, _frame_points(1)), _timeline(still=True), config):
        np.testing.assert_allclose(r.corrected_points, r.scanned_points, atol=1e-9)
        assert r.offtarget_pct == pytest.approx(0.0, abs=1e-9)
        np.testing.assert_array_equal(r.density_before.counts, r.density_after.counts)


def test_constant_speed_method_and_custom_nozzles() -> None:
    nozzle = nozzle_lever_arm(3.0, lateral_m=-0.2)
    config = PipelineConfig(
        roi=ROI,
        models=("rigid",),
        distances_m=(3.0,),
        distance_method="constant_speed",
        speed_mps=1.5,
        nozzles=(nozzle,),
    )
    (r,) = process_tree(TreeFrame(0, 2.0, _frame_points(2)), _timeline(still=True), config)
    assert r.t_spray_s == pytest.approx(2.0 + 3.0 / 1.5)
    # Still attitude: the points move by the track displacement seen in the body, minus the lever arm.
    timeline = _timeline(still=True)
    sense, spray = timeline.pose_at(2.0), timeline.pose_at(4.0)
    shift = sense.rotation.T @ (sense.translation - spray.translation) - nozzle.translation
    assert np.linalg.norm(sense.translation - spray.translation) == pytest.approx(2.5)
    np.testing.assert_allclose(
        r.corrected_points - r.scanned_points, np.tile(shift, (r.n_points_canopy, 1)), atol=1e-9
    )
    assert shift[0] == pytest.approx(3.0 - 2.5, abs=0.01)


def test_deskew_moves_points_into_the_reference_body_frame() -> None:
    timeline = _timeline(still=True)
    world_point = np.array([5.0, -3.0, 1.0])
    times = np.linspace(1.0, 1.2, 50)
    rot, pos = timeline.poses_at(times)
    seen = np.einsum("nji,nj->ni", rot, world_point - pos)  # body coordinates at each time
    ref = timeline.pose_at(1.1)
    expected = ref.rotation.T @ (world_point - ref.translation)
    np.testing.assert_allclose(deskew(seen, times, 1.1, timeline), np.tile(expected, (50, 1)), atol=1e-9)


def test_bad_input_names_the_problem() -> None:
    pts = _frame_points()
    bad = pts.copy()
    bad[10, 2] = np.nan
    with pytest.raises(InvalidPointsError, match=r"tree 3: points_body.*row 10"):
        TreeFrame(3, 1.0, bad)
    with pytest.raises(InvalidPointsError, match=r"\(N, 3\)"):
        TreeFrame(3, 1.0, pts[:, :2])
    with pytest.raises(InvalidPointsError, match="point_times_s has 5 entries"):
        TreeFrame(3, 1.0, pts, np.zeros(5))
    with pytest.raises(InvalidPointsError, match="t_ref_s"):
        TreeFrame(3, float("inf"), pts)
    config = PipelineConfig(roi=ROI)
    with pytest.raises(EmptyCloudError, match="no points"):
        process_tree(TreeFrame(3, 1.0, np.zeros((0, 3))), _timeline(), config)
    with pytest.raises(EmptyCloudError, match="inside the ROI"):
        process_tree(TreeFrame(3, 1.0, pts + np.array([0.0, 20.0, 0.0])), _timeline(), config)
    with pytest.raises(OutOfCoverageError):
        process_tree(TreeFrame(3, 8.0, pts), _timeline(), config)  # 7.32 m after t = 8 s is past the end
    for kwargs, what in [
        ({"models": ("euler",)}, "models"),
        ({"distances_m": ()}, "distances_m"),
        ({"distances_m": (-1.0,)}, "distances_m"),
        ({"shrink": 1.5}, "shrink"),
        ({"distance_method": "guess"}, "distance_method"),
        ({"speed_mps": 0.0}, "speed_mps"),
        ({"nozzles": (nozzle_lever_arm(1.0),)}, "nozzles"),
        ({"boundary_thin_m": -0.1}, "boundary_thin_m"),
    ]:
        with pytest.raises(ConfigError, match=what):
            PipelineConfig(roi=ROI, **kwargs)  # type: ignore[arg-type]


def test_records_are_frozen_and_own_their_arrays(results: list) -> None:
    pts = _frame_points()
    frame = TreeFrame(1, 1.5, pts)
    pts[0, 0] = 99.0  # the caller's array is not shared
    assert frame.points_body[0, 0] != 99.0
    r = results[0]
    for array in (
        frame.points_body,
        r.scanned_points,
        r.corrected_points,
        r.polygon_scanned,
        r.density_before.counts,
        r.density_after.observed,
        r.ground.inliers,
    ):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 0


def test_results_survive_a_pickle_round_trip(results: list) -> None:
    # The replay hands frames and results between processes.
    back = pickle.loads(pickle.dumps(results[4]))
    assert (back.model, back.distance_m, back.offtarget_pct) == (
        results[4].model,
        results[4].distance_m,
        results[4].offtarget_pct,
    )
    np.testing.assert_array_equal(back.corrected_points, results[4].corrected_points)
    np.testing.assert_array_equal(back.density_after.counts, results[4].density_after.counts)
    assert back.density_after.grid == results[4].density_after.grid


def test_boundaries_are_exact_unless_thinning_is_asked_for(results: list) -> None:
    # The default is MATLAB's boundary() on every canopy point; thinning is an explicit option.
    first = results[0]
    np.testing.assert_array_equal(first.polygon_scanned, boundary_polygon(first.scanned_points[:, [0, 2]]))
    for r in results:
        np.testing.assert_array_equal(r.polygon_corrected, boundary_polygon(r.corrected_points[:, [0, 2]]))
    config = PipelineConfig(roi=ROI, boundary_thin_m=FAST_BOUNDARY_THIN_M)
    thinned = process_tree(TreeFrame(7, 1.5, _frame_points()), _timeline(), config)[0]
    expected = boundary_polygon(thinned.scanned_points[:, [0, 2]], thin_cell_m=FAST_BOUNDARY_THIN_M)
    np.testing.assert_array_equal(thinned.polygon_scanned, expected)
    assert thinned.area_scanned_m2 != first.area_scanned_m2
