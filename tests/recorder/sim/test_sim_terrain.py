"""Terrain presets: the vehicle's attitude at the reference tree and after 2.44/4.88/7.32 m of track
matches the study's table (method.md) within 1 degree; flat is flat; free targets are met."""

from __future__ import annotations

import numpy as np
import pytest

from canopycorr.frames import matrix_to_attitude, wrap_deg
from recorder.sim import SimConfig, SimulatedDrive
from recorder.sim.terrain import fold

# method.md: attitude at the reference tree and its change at 2.44 / 4.88 / 7.32 m
STUDY = {
    "site1": ((2.32, 12.04, 136.16), ((1.29, 3.36, 4.83), (4.68, 8.77, 13.46), (0.02, 0.39, 0.57))),
    "site2": ((9.38, 0.79, 135.38), ((2.54, 2.89, 3.15), (1.28, 1.94, 2.27), (0.39, 0.61, 0.73))),
    "site3": ((7.95, 9.73, 136.55), ((4.73, 6.93, 8.79), (7.95, 10.24, 14.06), (0.41, 1.22, 0.71))),
}
DISTANCES = (2.44, 4.88, 7.32)


def _attitude_after_track(drive: SimulatedDrive, t0: float, d: float) -> np.ndarray:
    truth = drive.truth
    t = t0 + np.arange(0.0, 12.0, 0.001)
    _, pos = truth.body_poses(t)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
    td = float(np.interp(d, arc, t))
    rot, _ = truth.body_poses(np.array([td]))
    return np.array([v[0] for v in matrix_to_attitude(rot)])


@pytest.mark.parametrize("site", sorted(STUDY))
def test_preset_reproduces_the_study_attitudes(site: str) -> None:
    drive = SimulatedDrive(SimConfig(site=site, duration_s=14.0, seed=3))
    truth = drive.truth
    t0 = truth.sensing_time(truth.reference_tree)
    assert truth.t_start_s < t0 < truth.t_end_s
    ref = _attitude_after_track(drive, t0, 0.0)
    (r0, p0, y0), changes = STUDY[site]
    assert ref[0] == pytest.approx(r0, abs=1.0)
    assert ref[1] == pytest.approx(p0, abs=1.0)
    assert wrap_deg(ref[2] - y0) == pytest.approx(0.0, abs=1.0)
    for k, d in enumerate(DISTANCES):
        att = _attitude_after_track(drive, t0, d)
        change = att - ref
        change[2] = wrap_deg(change[2])
        expected = np.array([changes[0][k], changes[1][k], changes[2][k]])
        assert change == pytest.approx(expected, abs=1.0), f"{site} at {d} m"
    # the tuning itself is much tighter than the 1 degree the study's figures ask for
    assert drive.drive.tuning.residual_deg < 0.1


def test_flat_is_level_and_the_lidar_is_at_its_height() -> None:
    drive = SimulatedDrive(SimConfig(site="flat", duration_s=3.0, steering_wander_m=0.0))
    truth = drive.truth
    t = truth.t_start_s + np.linspace(0.0, 3.0, 50)
    rot, pos = truth.lidar_poses(t)
    roll, pitch, yaw = matrix_to_attitude(truth.body_poses(t)[0])
    np.testing.assert_allclose(roll, 0.0, atol=1e-9)
    np.testing.assert_allclose(pitch, 0.0, atol=1e-9)
    np.testing.assert_allclose(yaw, 136.0, atol=1e-6)
    np.testing.assert_allclose(pos[:, 2] - truth.terrain_height(pos[:, 0], pos[:, 1]), 1.70, atol=1e-9)
    # spin axis of the study mount points backwards along the row
    np.testing.assert_allclose(rot[:, :, 2], -np.broadcast_to(truth.row_direction, (50, 3)), atol=1e-9)


def test_free_targets_are_met() -> None:
    targets = ((0.0, -3.0, 5.0, 120.0), (3.0, 1.0, 9.0, 121.0), (6.0, 4.0, 2.0, 120.5))
    cfg = SimConfig(
        site="flat", duration_s=12.0, heading_deg=120.0, terrain_targets=targets, reference_tree=3
    )
    drive = SimulatedDrive(cfg)
    t0 = drive.truth.sensing_time(3)
    for d, roll, pitch, yaw in targets:
        att = _attitude_after_track(drive, t0, d)
        assert att == pytest.approx([roll, pitch, yaw], abs=0.1)


def test_fold_is_a_mirrored_periodic_pattern() -> None:
    u = np.array([-8.0, -1.0, 0.0, 1.0, 7.32, 8.0, 14.64, 15.64])
    np.testing.assert_allclose(fold(u, 7.32), [6.64, 1.0, 0.0, 1.0, 7.32, 6.64, 0.0, 1.0], atol=1e-12)


def test_speed_and_heading_follow_the_config() -> None:
    drive = SimulatedDrive(SimConfig(site="site2", duration_s=20.0))
    truth = drive.truth
    t = truth.t_start_s + np.arange(0.0, 20.0, 0.01)
    _, pos = truth.body_poses(t)
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=1) / 0.01 * 3.6
    assert speed.mean() == pytest.approx(4.5, abs=0.3)
    assert speed.min() >= 4.0 - 0.1 and speed.max() <= 5.0 + 0.1
    horizontal = pos[-1, :2] - pos[0, :2]
    bearing = np.rad2deg(np.arctan2(horizontal[0], horizontal[1])) % 360
    assert bearing == pytest.approx(truth.row_bearing_deg, abs=0.5)
    assert truth.row_bearing_deg == pytest.approx(136.0, abs=1.5)


def test_speed_variation_and_steering_wander_are_real_and_configurable() -> None:
    def track(**kw: float) -> tuple[np.ndarray, np.ndarray]:
        truth = SimulatedDrive(SimConfig(site="site2", duration_s=20.0, **kw)).truth  # type: ignore[arg-type]
        _, pos = truth.body_poses(truth.t_start_s + np.arange(0.0, 20.0, 0.01))
        speed = np.linalg.norm(np.diff(pos, axis=0), axis=1) / 0.01 * 3.6
        return speed, truth.world_to_row(pos)[:, 1]

    speed, lateral = track()
    assert speed.std() > 0.1  # 4.5 +- 0.4 km/h by default
    steady, _ = track(speed_variation_kmh=0.0)
    assert steady.std() < 0.01 and steady.mean() == pytest.approx(4.5, abs=0.05)
    _, straight = track(steering_wander_m=0.0)
    wander = lateral - straight  # same terrain and speed: only the steering differs
    assert 0.01 < np.abs(wander).max() < 0.05
