"""Engine pieces without a drive file: truth scoring of one tree, incremental tree finding."""

from __future__ import annotations

import numpy as np
import pytest

from canopycorr.frames import attitude_to_matrix
from canopycorr.timeline import InsTimeline
from replay.band import BandScan
from replay.engine import ReplayConfig, TreeJob, TreeTracker, pipeline_config, run_tree
from replay.reader import ReplayInputError
from replay.truth import TruthCoverageError, TruthPoses

SPEED = 1.25


def _motion(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Driving east on rolling ground: roll and pitch vary, the track climbs with the pitch."""
    roll = 4.0 * np.sin(0.35 * t)
    pitch = 6.0 * np.sin(0.25 * t + 0.3)
    yaw = np.full_like(t, 90.0)
    x = SPEED * t
    z = 0.4 * np.sin(0.2 * t)
    pos = np.stack([x, np.zeros_like(t), z], -1)
    return roll, pitch, yaw, pos


def _timeline(t_end: float = 20.0) -> tuple[InsTimeline, TruthPoses]:
    t = np.arange(0.0, t_end, 0.02)
    roll, pitch, yaw, pos = _motion(t)
    timeline = InsTimeline(t, roll, pitch, yaw, pos)
    truth = TruthPoses(t, attitude_to_matrix(roll, pitch, yaw), pos)
    return timeline, truth


def _tree_points(rng: np.random.Generator) -> np.ndarray:
    canopy = np.column_stack(
        [rng.uniform(-0.5, 0.5, 1500), rng.uniform(-3.0, -2.2, 1500), rng.uniform(-0.8, 1.6, 1500)]
    )
    ground = np.column_stack(
        [rng.uniform(-0.6, 0.6, 600), rng.uniform(-3.5, -2.0, 600), rng.normal(-1.7, 0.01, 600)]
    )
    return np.vstack([canopy, ground])


def _job(t_ref: float, points: np.ndarray) -> TreeJob:
    from canopycorr.pipeline import TreeFrame

    times = np.full(points.shape[0], t_ref)
    return TreeJob(TreeFrame(0, t_ref, points, times), points, times, 0.0)


def test_rigid_matches_the_truth_and_no_correction_does_not() -> None:
    timeline, truth = _timeline()
    config = pipeline_config(ReplayConfig(models=("paper", "so3", "rigid"), distances_m=(2.44, 4.88)))
    out = run_tree(_job(4.0, _tree_points(np.random.default_rng(1))), timeline, truth, config)
    assert not isinstance(out, str)
    assert len(out) == 6
    errors = {(o.result.model, o.result.distance_m): o for o in out}
    for d in (2.44, 4.88):
        rigid = errors[("rigid", d)]
        assert rigid.error_corrected_m is not None and rigid.error_uncorrected_m is not None
        # INS == truth and every point at t_ref: rigid is exact up to the interpolation of both.
        assert rigid.error_corrected_m < 2e-3
        assert rigid.error_uncorrected_m > 0.05
        for model in ("paper", "so3"):
            o = errors[(model, d)]
            assert o.error_uncorrected_m == pytest.approx(rigid.error_uncorrected_m)
            assert o.error_corrected_m is not None and o.error_corrected_m > rigid.error_corrected_m


def test_truth_scoring_sees_an_ins_roll_error() -> None:
    timeline, _ = _timeline()
    t = timeline.t_s
    roll, pitch, yaw, pos = _motion(t)
    # The true roll drifts 0.5 deg/s away from what the INS says: 2.44 m is ~1.95 s, ~1 deg.
    truth = TruthPoses(t, attitude_to_matrix(roll + 0.5 * t, pitch, yaw), pos)
    config = pipeline_config(ReplayConfig(models=("rigid",), distances_m=(2.44,)))
    out = run_tree(_job(4.0, _tree_points(np.random.default_rng(2))), timeline, truth, config)
    assert not isinstance(out, str)
    err = out[0].error_corrected_m
    # ~0.98 deg of roll at ~2.6 m from the roll axis moves points ~4.4 cm.
    assert err is not None and 0.02 < err < 0.08


def test_truth_outside_its_coverage_is_refused() -> None:
    _, truth = _timeline(5.0)
    with pytest.raises(TruthCoverageError, match="truth track ends"):
        truth.time_after(4.0, 2.44)


def test_empty_tree_gives_a_reason_not_an_exception() -> None:
    timeline, truth = _timeline()
    config = pipeline_config(ReplayConfig())
    far = np.array([[0.0, 9.0, 0.0], [0.1, 9.0, 0.1], [0.2, 9.0, 0.0]])
    out = run_tree(_job(4.0, far), timeline, truth, config)
    assert isinstance(out, str) and out.startswith("tree 0:")


def _band_scans(centers: list[float], scan_step: float, length: float, rng: np.random.Generator):
    """Scans every scan_step metres; each sees the trees within +-0.67 m of its position."""
    for i, s0 in enumerate(np.arange(0.0, length, scan_step)):
        pts = []
        for c in centers:  # canopy densest at the trunk: a normal profile, sigma 0.2 m
            a = rng.normal(c, 0.2, 600)
            pts.append(a[np.abs(a - s0) <= 0.67])
        along = np.concatenate(pts) if pts else np.zeros(0)
        body = np.column_stack([along - s0, np.full(along.size, -2.5), np.zeros(along.size)])
        times = np.full(along.size, float(i))
        yield BandScan(i, float(i), float(s0), body, body, times, along), along


def test_tracker_finds_each_tree_once_and_skips_the_missing_one() -> None:
    spacing = 1.22
    centers = [2.0 + spacing * k for k in range(20) if k != 7]
    tracker = TreeTracker(spacing)
    jobs = []
    for band, along in _band_scans(centers, 0.25, 28.0, np.random.default_rng(3)):
        jobs += tracker.add(band, along)
    jobs += tracker.finish()
    found = np.array(sorted(j.row_position_m for j in jobs))
    assert len(found) == len(centers)
    assert np.abs(found - np.array(centers)).max() < 0.1
    assert [j.frame.tree_id for j in jobs] == list(range(len(centers)))
    # Each job's frame comes from the scan centred nearest its tree (within half a scan step).
    for j in jobs:
        assert abs(float(np.median(j.frame.points_body[:, 0]))) < 0.3


def test_config_rejects_unknown_model() -> None:
    with pytest.raises(ReplayInputError, match="--model"):
        ReplayConfig(models=("euler",))
