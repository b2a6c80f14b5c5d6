"""Ground truth API: consistent poses, nozzle pass times, canopy in the nozzle frame, metadata."""

from __future__ import annotations

import numpy as np
import pytest

from recorder.sim import GroundTruth, SimConfig, SimulatedDrive, TruthError


@pytest.fixture(scope="module")
def drive() -> SimulatedDrive:
    return SimulatedDrive(SimConfig(site="site1", duration_s=8.0, seed=9))


def test_lidar_and_nozzle_poses_chain_from_the_body(drive: SimulatedDrive) -> None:
    truth = drive.truth
    t = truth.t_start_s + np.linspace(0.5, 7.5, 20)
    rb, pb = truth.body_poses(t)
    rl, pl = truth.lidar_poses(t)
    mount = drive.config.body_T_lidar
    np.testing.assert_allclose(rl, rb @ mount.rotation, atol=1e-12)
    np.testing.assert_allclose(pl, pb + rb @ mount.translation, atol=1e-12)
    rn, pn = truth.nozzle_poses(t, 2.44)
    np.testing.assert_allclose(rn, rb)
    np.testing.assert_allclose(np.linalg.norm(pn - pb, axis=1), 2.44, atol=1e-12)
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", np.swapaxes(rb, 1, 2), pn - pb), [[-2.44, 0, 0]] * 20, atol=1e-12
    )


def test_trees_stand_on_the_terrain_in_the_target_row(drive: SimulatedDrive) -> None:
    truth = drive.truth
    trees = truth.trees
    assert trees[truth.reference_tree].present
    pos = np.array([t.position_world for t in trees])
    np.testing.assert_allclose(pos[:, 2], truth.terrain_height(pos[:, 0], pos[:, 1]), atol=1e-9)
    # the target row is on the vehicle's right, about 2.5 m off base_link
    t = truth.sensing_time(truth.reference_tree)
    _rot, p = truth.lidar_poses(np.array([t]))
    offset = pos[truth.reference_tree] - p[0]
    assert float(offset @ truth.row_direction) == pytest.approx(0.0, abs=1e-4)  # the LiDAR passes the trunk
    lateral = np.cross(truth.row_direction, [0.0, 0.0, 1.0])  # pointing right of the row
    assert float(offset @ lateral) == pytest.approx(2.5, abs=0.4)
    spacing = np.diff([t.along_row_m for t in trees])
    assert spacing.mean() == pytest.approx(1.22, abs=0.01)
    assert 0 < sum(not t.present for t in trees) < len(trees) / 4


def test_nozzle_passes_the_tree_at_its_pass_time(drive: SimulatedDrive) -> None:
    truth = drive.truth
    ref = truth.reference_tree
    tree = truth.trees[ref]
    t_sense = truth.sensing_time(ref)
    previous = t_sense
    for d in drive.config.distances_m:
        t_pass = truth.nozzle_pass_time(ref, d)
        _, pn = truth.nozzle_poses(np.array([t_pass]), d)
        assert float((pn[0] - tree.position_world) @ truth.row_direction) == pytest.approx(0.0, abs=1e-4)
        assert t_pass > previous
        previous = t_pass
    # at about 4.5 km/h, 2.44 m take roughly 1.94 s (the study's constant-speed figure)
    assert truth.nozzle_pass_time(ref, 2.44) - t_sense == pytest.approx(1.94, abs=0.3)


def test_canopy_points_in_the_nozzle_frame(drive: SimulatedDrive) -> None:
    truth = drive.truth
    ref = truth.reference_tree
    world = truth.canopy_points_world(ref)
    assert len(world) > 2000
    t, nozzle = truth.canopy_points_nozzle(ref, 4.88)
    rot, pos = truth.nozzle_poses(np.array([t]), 4.88)
    np.testing.assert_allclose(nozzle @ rot[0].T + pos[0], world, atol=1e-9)
    # the tree stands about 2.5 m to the right of the nozzle and within a tree width along the row
    assert np.median(nozzle[:, 1]) == pytest.approx(-2.5, abs=0.5)
    assert abs(np.median(nozzle[:, 0])) < 0.3
    body = truth.canopy_points_body(ref, truth.sensing_time(ref))
    assert body.shape == world.shape
    height = world[:, 2] - truth.trees[ref].position_world[2]
    assert height.min() > 0.2 and height.max() < 4.0


def test_queries_outside_the_drive_raise(drive: SimulatedDrive) -> None:
    truth = drive.truth
    with pytest.raises(TruthError, match=r"covered: -2\.0\.\.\d+"):
        truth.body_poses(np.array([truth.t_start_s - 100.0]))
    with pytest.raises(TruthError, match="tree 10000"):
        truth.canopy_points_world(10000)


def test_metadata_round_trip_rebuilds_the_same_truth(drive: SimulatedDrive) -> None:
    meta = drive.truth.to_metadata()
    assert all(isinstance(v, str) for v in meta.values())
    rebuilt = GroundTruth.from_metadata(meta)
    t = drive.truth.t_start_s + np.linspace(0, 8, 11)
    for a, b in zip(rebuilt.body_poses(t), drive.truth.body_poses(t), strict=True):
        np.testing.assert_array_equal(a, b)
    ref = drive.truth.reference_tree
    np.testing.assert_array_equal(rebuilt.canopy_points_world(ref), drive.truth.canopy_points_world(ref))
    with pytest.raises(TruthError, match="lacks keys"):
        GroundTruth.from_metadata({"config": meta["config"]})
    tampered = dict(meta, row_bearing_deg="12.0")
    with pytest.raises(TruthError, match="different simulator version"):
        GroundTruth.from_metadata(tampered)
