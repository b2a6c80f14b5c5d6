"""The correction models scored against the simulator's ground truth: which direction is right.

The simulator moves the vehicle over the site's terrain and knows every canopy point in the world.
For each tree: the canopy in base_link when the LiDAR passes the trunk, and the true canopy in the
nozzle frame when the nozzle 2.44 m behind passes it. The ``rigid`` model, fed the true poses, must
reproduce that exactly (so ``parent_T_child`` composes the right way round); the ``paper`` model as
printed rotates roll the wrong way under the INS convention, so flipping its roll term brings it
onto ``so3``, and as printed it does worse than no correction where the roll changes.
"""

from __future__ import annotations

import numpy as np
import pytest

from canopycorr.correction import Pose, attitude_difference, correct, correct_points, relative_rotation
from canopycorr.frames import nozzle_lever_arm
from recorder.sim import SimConfig, SimulatedDrive

DISTANCE_M = 2.44


def mean_error(predicted: np.ndarray, truth: np.ndarray) -> float:
    return float(np.linalg.norm(predicted - truth, axis=1).mean())


@pytest.mark.parametrize("site", ["site2", "site3"])  # lateral slope; both slopes
def test_models_against_the_simulators_truth(site: str) -> None:
    truth = SimulatedDrive(SimConfig(site=site, duration_s=20.0, seed=1)).truth
    nozzle = nozzle_lever_arm(DISTANCE_M)
    rolling = 0
    for tree in truth.sensed_trees()[:6]:
        t_sense = truth.sensing_time(tree)
        t_spray, canopy_nozzle = truth.canopy_points_nozzle(tree, DISTANCE_M)
        canopy_body = truth.canopy_points_body(tree, t_sense)
        rot, pos = truth.body_poses(np.array([t_sense, t_spray]))
        sense, spray = Pose(t_sense, rot[0], pos[0]), Pose(t_spray, rot[1], pos[1])

        rigid = correct("rigid", canopy_body, sense, spray, nozzle)
        assert mean_error(rigid, canopy_nozzle) < 1e-9, tree

        d_roll, d_pitch, d_yaw = attitude_difference(sense, spray)
        if abs(d_roll) < 1.0:
            continue  # too little roll change to tell the signs apart
        rolling += 1
        paper = correct_points(canopy_body, d_roll, d_pitch, d_yaw)
        flipped = correct_points(canopy_body, -d_roll, d_pitch, d_yaw)
        so3 = correct("so3", canopy_body, sense, spray, nozzle)
        e_none = mean_error(canopy_body, canopy_nozzle)
        e_paper, e_flipped, e_so3 = (mean_error(p, canopy_nozzle) for p in (paper, flipped, so3))
        assert e_flipped < 0.6 * e_paper, (tree, d_roll, e_paper, e_flipped)
        assert abs(e_flipped - e_so3) < 0.01, (tree, e_flipped, e_so3)  # flipped roll ~ SO(3)
        assert e_so3 < e_none < e_paper, (tree, e_so3, e_none, e_paper)
    assert rolling >= 3


def _residual_spread(truth: np.ndarray, predicted: np.ndarray) -> float:
    """RMS distance of the residuals from their mean: 0 when prediction and truth differ by a shift."""
    residual = truth - predicted
    return float(np.sqrt(np.mean(np.sum((residual - residual.mean(axis=0)) ** 2, axis=1))))


@pytest.mark.parametrize("site", ["site1", "site2", "site3"])
def test_so3_turns_the_canopy_the_right_way(site: str) -> None:
    """Between sensing and spraying the canopy undergoes one rotation and one translation, so the
    residual of a correctly oriented rotation is one vector for every point (zero spread), whatever
    the translation that so3 ignores. R_spray^T R_sense gives that; its inverse does not."""
    truth = SimulatedDrive(SimConfig(site=site, duration_s=14.0, seed=5)).truth
    turned = 0
    for tree in truth.sensed_trees():
        t_sense = truth.sensing_time(tree)
        for distance in (2.44, 4.88, 7.32):
            try:
                t_spray, canopy_nozzle = truth.canopy_points_nozzle(tree, distance)
            except ValueError:
                continue  # the nozzle does not reach this tree inside the drive
            rot, pos = truth.body_poses(np.array([t_sense, t_spray]))
            sense, spray = Pose(t_sense, rot[0], pos[0]), Pose(t_spray, rot[1], pos[1])
            canopy_body = truth.canopy_points_body(tree, t_sense)
            so3 = correct("so3", canopy_body, sense, spray, nozzle_lever_arm(distance))
            assert _residual_spread(canopy_nozzle, so3) < 1e-9, (tree, distance)
            rel = relative_rotation(sense.rotation, spray.rotation)
            inverse = canopy_body @ rel  # rows: rel^T @ p, the opposite direction
            angle = np.degrees(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1)))
            if angle > 1.0:  # a real attitude change: the wrong direction must be clearly worse
                assert _residual_spread(canopy_nozzle, inverse) > 0.01, (tree, distance, angle)
                turned += 1
    assert turned >= 3
