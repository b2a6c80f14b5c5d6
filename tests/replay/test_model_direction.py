"""Which way the attitude change is applied, decided by the simulator's ground truth.

For every sensed tree of a sloped drive: its true canopy in base_link at the sensing time, and in
the nozzle frame when the nozzle passes it. Between the two the canopy undergoes one rotation and
one translation, so the residual (truth - prediction) of a correctly oriented rotation is the same
vector for every point: its spread is zero. The spread of the residual therefore tells which
direction of the relative rotation is right, independent of the translation that ``so3`` ignores.
"""

from __future__ import annotations

import numpy as np
import pytest

from canopycorr.correction import Pose, correct, relative_rotation
from canopycorr.frames import nozzle_lever_arm
from recorder.sim import SimConfig, SimulatedDrive


def _residual_spread(truth: np.ndarray, predicted: np.ndarray) -> float:
    """RMS distance of the residuals from their mean: 0 when prediction and truth differ by a shift."""
    residual = truth - predicted
    return float(np.sqrt(np.mean(np.sum((residual - residual.mean(axis=0)) ** 2, axis=1))))


@pytest.fixture(scope="module", params=["site1", "site2", "site3"])
def scenes(request: pytest.FixtureRequest) -> list[tuple[Pose, Pose, np.ndarray, np.ndarray, float]]:
    """(sense pose, spray pose, canopy in body at sensing, canopy in nozzle frame, distance) per tree."""
    drive = SimulatedDrive(SimConfig(site=request.param, duration_s=14.0, seed=5))
    truth = drive.truth
    out = []
    for tree_id in truth.sensed_trees():
        t_sense = truth.sensing_time(tree_id)
        for distance in (2.44, 4.88, 7.32):
            try:
                t_spray, in_nozzle = truth.canopy_points_nozzle(tree_id, distance)
            except ValueError:
                continue  # the nozzle does not reach this tree inside the drive
            r, p = truth.body_poses(np.array([t_sense, t_spray]))
            sense = Pose(time_s=t_sense, rotation=r[0], translation=p[0])
            spray = Pose(time_s=t_spray, rotation=r[1], translation=p[1])
            in_body = truth.canopy_points_body(tree_id, t_sense)
            out.append((sense, spray, in_body, in_nozzle, distance))
    assert len(out) >= 6, "the drive must give several tree/distance pairs"
    return out


def test_rigid_with_true_poses_reproduces_the_truth_exactly(scenes: list) -> None:
    for sense, spray, in_body, in_nozzle, distance in scenes:
        predicted = correct("rigid", in_body, sense, spray, nozzle_lever_arm(distance))
        np.testing.assert_allclose(predicted, in_nozzle, atol=1e-9)


def test_so3_turns_the_canopy_the_right_way(scenes: list) -> None:
    """R_spray^T R_sense leaves only a shift; its inverse leaves a spread of centimetres."""
    for sense, spray, in_body, in_nozzle, distance in scenes:
        so3 = correct("so3", in_body, sense, spray, nozzle_lever_arm(distance))
        assert _residual_spread(in_nozzle, so3) < 1e-9
        rel = relative_rotation(sense.rotation, spray.rotation)
        inverse = in_body @ rel  # rows: rel^T @ p, the opposite direction
        angle = np.degrees(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1)))
        if angle > 1.0:  # a real attitude change: the wrong direction must be clearly worse
            assert _residual_spread(in_nozzle, inverse) > 0.01


def test_the_study_equations_get_roll_backwards_under_the_ins_convention(scenes: list) -> None:
    """The paper model as printed vs the same model with the roll difference negated.

    With roll positive right side down (Inertial Labs, NMEA $PASHR) the physical rotation about x
    is Rx(-d_roll); the study's equations apply Rx(+d_roll). Negating the roll difference brings
    the paper model to the so3 answer up to the small-angle error of subtracting Euler angles.
    """
    checked = 0
    for sense, spray, in_body, in_nozzle, distance in scenes:
        lever = nozzle_lever_arm(distance)
        d_roll = abs(spray.attitude_deg[0] - sense.attitude_deg[0])
        if d_roll < 0.5:
            continue  # too little roll change to tell the two signs apart
        as_printed = correct("paper", in_body, sense, spray, lever)
        roll_flipped_spray = Pose.from_attitude(
            spray.time_s,
            2 * sense.attitude_deg[0] - spray.attitude_deg[0],
            spray.attitude_deg[1],
            spray.attitude_deg[2],
            spray.translation,
        )
        flipped = correct("paper", in_body, sense, roll_flipped_spray, lever)
        assert _residual_spread(in_nozzle, flipped) < 0.35 * _residual_spread(in_nozzle, as_printed)
        checked += 1
    assert checked >= 3
