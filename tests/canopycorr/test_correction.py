"""Tests of the correction models: exact values, identities, the study's sanity figure, physics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from canopycorr.correction import (
    MODEL_NAMES,
    Pose,
    attitude_difference,
    correct,
    correct_points,
    nozzle_T_body_sense,
    paper_matrix,
    relative_rotation,
)
from canopycorr.errors import ConfigError, InvalidPointsError
from canopycorr.frames import (
    BODY_FRAME,
    WORLD_FRAME,
    Transform,
    attitude_to_matrix,
    nozzle_lever_arm,
    rot_x,
    rot_y,
    rot_z,
)

S2, S3, S6 = math.sqrt(2.0), math.sqrt(3.0), math.sqrt(6.0)

angles = st.floats(-180.0, 180.0, allow_nan=False)
small_angles = st.floats(-30.0, 30.0, allow_nan=False)
coords = st.floats(-50.0, 50.0, allow_nan=False)
point_sets = arrays(np.float64, st.tuples(st.integers(1, 20), st.just(3)), elements=coords)


def deg(a: float) -> float:
    return math.radians(a)


# ---------------------------------------------------------------- paper model, exact values


@pytest.mark.parametrize(
    ("point", "change", "expected"),
    [
        ((1.0, 0.0, 0.0), (0.0, 0.0, 90.0), (0.0, 1.0, 0.0)),  # Rz(90) x -> y
        ((0.0, 0.0, 1.0), (0.0, 90.0, 0.0), (1.0, 0.0, 0.0)),  # Ry(90) z -> x
        ((0.0, 1.0, 0.0), (90.0, 0.0, 0.0), (0.0, 0.0, 1.0)),  # Rx(90) y -> z
        ((1.0, 2.0, 3.0), (0.0, 0.0, 180.0), (-1.0, -2.0, 3.0)),
        ((1.0, 2.0, 3.0), (180.0, 0.0, 0.0), (1.0, -2.0, -3.0)),
    ],
)
def test_paper_axis_rotations_exact(point, change, expected) -> None:
    out = correct_points(np.array([point]), *change)
    np.testing.assert_allclose(out[0], expected, atol=1e-15)


def test_paper_hand_computed_general_point() -> None:
    # r = 30, p = 45, w = 60 deg on P = (1, 2, 3), worked through equations (3)-(5) by hand:
    # s3 = 1/2 - sqrt3, s1 = 1 + sqrt3/2, s2 = sqrt2/2 (s3 - 3)
    expected = np.array(
        [
            S2 / 2 * (3.5 - S3),
            S3 / 2 + 3 / 4 - S2 / 4 * (2.5 + S3),
            1 / 2 + S3 / 4 + S6 / 4 * (2.5 + S3),
        ]
    )
    out = correct_points(np.array([[1.0, 2.0, 3.0]]), 30.0, 45.0, 60.0)
    np.testing.assert_allclose(out[0], expected, rtol=0, atol=1e-14)
    out_rad = correct_points(np.array([[1.0, 2.0, 3.0]]), deg(30), deg(45), deg(60), degrees=False)
    np.testing.assert_allclose(out_rad[0], expected, rtol=0, atol=1e-14)


def test_paper_zero_change_is_identity() -> None:
    pts = np.random.default_rng(1).normal(size=(100, 3)) * 5
    np.testing.assert_array_equal(correct_points(pts, 0.0, 0.0, 0.0), pts)


def test_paper_empty_cloud_stays_empty() -> None:
    assert correct_points(np.zeros((0, 3)), 1.0, 2.0, 3.0).shape == (0, 3)


@settings(max_examples=200, deadline=None)
@given(point_sets, angles, angles, angles)
def test_paper_equals_rx_ry_rz_product(pts, r, p, w) -> None:
    expected = pts @ (rot_x(deg(r)) @ rot_y(deg(p)) @ rot_z(deg(w))).T
    np.testing.assert_allclose(correct_points(pts, r, p, w), expected, atol=1e-12)
    np.testing.assert_allclose(pts @ paper_matrix(r, p, w).T, expected, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(point_sets, angles, angles, angles)
def test_paper_preserves_norms(pts, r, p, w) -> None:
    out = correct_points(pts, r, p, w)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), np.linalg.norm(pts, axis=1), atol=1e-11)


def study_sanity_points() -> np.ndarray:
    """20 canopy points standing in for the study's simulated tree.

    A 5 x 4 patch of lower canopy (x from -0.55 to -0.25 m, z from -1.85 to -1.55 m, y = 2.5 m
    +/- 5 cm of leaf depth): "about 2.5 m to the side and about 1.7 m below the sensor". Its centre
    (-0.4, 2.5, -1.7) is where the three quoted means agree: the change is linear in the point, so
    for a patch where each axis keeps its sign the mean absolute change is the change of the centre.
    """
    x, z = np.meshgrid(np.linspace(-0.55, -0.25, 5), np.linspace(-1.85, -1.55, 4))
    y = 2.5 + 0.05 * np.where(np.arange(20) % 2 == 0, 1.0, -1.0)
    return np.column_stack([x.ravel(), y, z.ravel()])


def test_paper_reproduces_study_sanity_figure() -> None:
    pts = study_sanity_points()
    assert pts.shape == (20, 3)
    change = np.abs(correct_points(pts, 20.0, 20.0, 0.0) - pts).mean(axis=0)
    # The study quotes 0.56 / 0.35 / 1.18 m to two decimals; allow 1 cm.
    np.testing.assert_allclose(change, [0.56, 0.35, 1.18], atol=0.01)


def test_equation_1_order_does_not_reproduce_sanity_figure() -> None:
    # The printed equation (1) order Rz Ry Rx misses the quoted x change by more than 30 cm.
    pts = study_sanity_points()
    m = rot_z(0.0) @ rot_y(deg(20)) @ rot_x(deg(20))
    change = np.abs(pts @ m.T - pts).mean(axis=0)
    assert abs(change[0] - 0.56) > 0.3


# ---------------------------------------------------------------- relative rotation (so3)

attitudes = st.tuples(angles, st.floats(-80.0, 80.0), st.floats(0.0, 360.0, exclude_max=True))


def mat(att: tuple[float, float, float]) -> np.ndarray:
    return attitude_to_matrix(*att)


@settings(max_examples=200, deadline=None)
@given(attitudes, attitudes, attitudes)
def test_relative_rotation_composes(a, b, c) -> None:
    ra, rb, rc = mat(a), mat(b), mat(c)
    np.testing.assert_allclose(
        relative_rotation(rb, rc) @ relative_rotation(ra, rb), relative_rotation(ra, rc), atol=1e-12
    )
    np.testing.assert_allclose(relative_rotation(ra, ra), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(relative_rotation(rb, ra), relative_rotation(ra, rb).T, atol=1e-12)


def test_relative_rotation_vectorised() -> None:
    r1 = attitude_to_matrix([1.0, 2.0], [3.0, 4.0], [10.0, 350.0])
    r2 = attitude_to_matrix([5.0, 6.0], [7.0, 8.0], [20.0, 5.0])
    out = relative_rotation(r1, r2)
    assert out.shape == (2, 3, 3)
    np.testing.assert_allclose(out[1], r2[1].T @ r1[1], atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(point_sets, attitudes, attitudes)
def test_so3_round_trip(pts, a, b) -> None:
    pa, pb = Pose.from_attitude(0.0, *a), Pose.from_attitude(1.0, *b)
    arm = nozzle_lever_arm(2.44)
    there = correct("so3", pts, pa, pb, arm)
    np.testing.assert_allclose(correct("so3", there, pb, pa, arm), pts, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(there, axis=1), np.linalg.norm(pts, axis=1), atol=1e-9)


def test_yaw_wrap_359_to_1_is_plus_2() -> None:
    sense, spray = Pose.from_attitude(0.0, 0.0, 0.0, 359.0), Pose.from_attitude(1.0, 0.0, 0.0, 1.0)
    d_roll, d_pitch, d_yaw = attitude_difference(sense, spray)
    assert d_yaw == pytest.approx(2.0, abs=1e-9)
    assert d_roll == pytest.approx(0.0, abs=1e-12)
    assert d_pitch == pytest.approx(0.0, abs=1e-12)
    # so3: the same +2 deg turn as going from 10 to 12 deg.
    np.testing.assert_allclose(
        relative_rotation(sense.rotation, spray.rotation),
        relative_rotation(mat((0.0, 0.0, 10.0)), mat((0.0, 0.0, 12.0))),
        atol=1e-12,
    )
    # the paper model gets the wrapped difference, so it turns by +2, not by -358.
    pts = np.array([[5.0, 0.0, 0.0]])
    np.testing.assert_allclose(
        correct("paper", pts, sense, spray, nozzle_lever_arm(2.44)),
        correct_points(pts, 0.0, 0.0, 2.0),
        atol=1e-9,
    )


# ---------------------------------------------------------------- physics: hand-built two-pose scenes

ARM = nozzle_lever_arm(2.44)


@pytest.mark.parametrize("model", ["so3", "rigid"])
def test_roll_right_side_down_lifts_a_point_on_the_right(model) -> None:
    # Heading north, level, then rolled 10 deg right side down on the spot (no lever arm). A point
    # 2.5 m to the right at sensor height now lies above the tilted body y axis.
    sense = Pose.from_attitude(0.0, 0.0, 0.0, 0.0)
    spray = Pose.from_attitude(1.0, 10.0, 0.0, 0.0)
    no_arm = Transform(BODY_FRAME, "nozzle", np.eye(3), np.zeros(3))
    out = correct(model, [[0.0, -2.5, 0.0]], sense, spray, no_arm)
    np.testing.assert_allclose(out[0], [0.0, -2.5 * math.cos(deg(10)), 2.5 * math.sin(deg(10))], atol=1e-12)


@pytest.mark.parametrize("model", ["so3", "rigid"])
def test_nose_up_lowers_a_point_ahead(model) -> None:
    sense = Pose.from_attitude(0.0, 0.0, 0.0, 0.0)
    spray = Pose.from_attitude(1.0, 0.0, 10.0, 0.0)
    no_arm = Transform(BODY_FRAME, "nozzle")
    out = correct(model, [[5.0, 0.0, 0.0]], sense, spray, no_arm)
    np.testing.assert_allclose(out[0], [5.0 * math.cos(deg(10)), 0.0, -5.0 * math.sin(deg(10))], atol=1e-12)


@pytest.mark.parametrize("model", ["paper", "so3", "rigid"])
def test_turning_right_moves_a_point_ahead_to_the_left(model) -> None:
    # Heading 0 -> 10 deg (clockwise, a right turn): a point straight ahead drifts to the left (+y).
    sense = Pose.from_attitude(0.0, 0.0, 0.0, 0.0)
    spray = Pose.from_attitude(1.0, 0.0, 0.0, 10.0)
    out = correct(model, [[5.0, 0.0, 0.0]], sense, spray, Transform(BODY_FRAME, "nozzle"))
    np.testing.assert_allclose(out[0], [5.0 * math.cos(deg(10)), 5.0 * math.sin(deg(10)), 0.0], atol=1e-12)


def test_paper_agrees_with_so3_for_pure_pitch_and_yaw_but_flips_roll() -> None:
    pts = study_sanity_points()
    level = Pose.from_attitude(0.0, 0.0, 0.0, 136.0)
    pitched = Pose.from_attitude(1.0, 0.0, 4.68, 136.0)
    turned = Pose.from_attitude(1.0, 0.0, 0.0, 136.57)
    rolled = Pose.from_attitude(1.0, 1.29, 0.0, 136.0)
    for spray in (pitched, turned):
        np.testing.assert_allclose(
            correct("paper", pts, level, spray, ARM), correct("so3", pts, level, spray, ARM), atol=1e-9
        )
    # With roll positive right side down, the physical relative rotation for a roll change dr is
    # Rx(-dr); the study's equations apply Rx(+dr).
    np.testing.assert_allclose(correct("paper", pts, level, rolled, ARM), pts @ rot_x(deg(1.29)).T, atol=1e-9)
    np.testing.assert_allclose(correct("so3", pts, level, rolled, ARM), pts @ rot_x(deg(-1.29)).T, atol=1e-9)


def test_rigid_straight_level_drive_by_the_nozzle_distance_is_identity() -> None:
    # Heading east, the vehicle drives 2.44 m; the nozzle 2.44 m behind base_link then stands where
    # base_link stood at sensing time, so it sees the canopy exactly as sensed.
    sense = Pose.from_attitude(0.0, 0.0, 0.0, 90.0, (100.0, 50.0, 3.0))
    spray = Pose.from_attitude(1.952, 0.0, 0.0, 90.0, (102.44, 50.0, 3.0))
    pts = study_sanity_points()
    np.testing.assert_allclose(correct("rigid", pts, sense, spray, ARM), pts, atol=1e-12)
    np.testing.assert_allclose(correct("so3", pts, sense, spray, ARM), pts, atol=1e-12)


def test_rigid_height_gain_lowers_points() -> None:
    # Same drive but the ground rose 0.2 m under the wheels (attitude unchanged): the canopy now sits
    # 0.2 m lower relative to the nozzle; the rotation-only models cannot see this.
    sense = Pose.from_attitude(0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0))
    spray = Pose.from_attitude(2.0, 0.0, 0.0, 0.0, (0.0, 2.44, 0.2))
    pts = study_sanity_points()
    np.testing.assert_allclose(correct("rigid", pts, sense, spray, ARM), pts - [0.0, 0.0, 0.2], atol=1e-12)


def test_rigid_world_point_seen_from_two_poses() -> None:
    # A world point seen from base_link at sensing time must come out at its coordinates in the
    # nozzle frame at spraying time, computed here independently from the nozzle's world pose.
    world_point = np.array([203.7, -41.2, 11.9])
    sense = Pose.from_attitude(10.0, 7.95, 9.73, 136.55, (200.0, -40.0, 12.5))
    spray = Pose.from_attitude(11.94, 12.68, 19.97, 137.26, (198.3, -38.2, 12.9))
    arm = nozzle_lever_arm(2.44, lateral_m=-0.3, vertical_m=-0.5)

    seen = sense.rotation.T @ (world_point - sense.translation)
    nozzle_rotation = spray.rotation @ arm.rotation
    nozzle_position = spray.rotation @ arm.translation + spray.translation
    expected = nozzle_rotation.T @ (world_point - nozzle_position)

    out = correct("rigid", seen[None, :], sense, spray, arm)
    np.testing.assert_allclose(out[0], expected, atol=1e-10)
    # so3 gets the rotation part right and nothing else.
    rot_only = spray.rotation.T @ sense.rotation @ seen
    np.testing.assert_allclose(correct("so3", seen[None, :], sense, spray, arm)[0], rot_only, atol=1e-10)
    t = nozzle_T_body_sense(sense, spray, arm)
    assert (t.parent, t.child) == (arm.child, BODY_FRAME)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(coords, min_size=3, max_size=3),
    attitudes,
    attitudes,
    st.lists(coords, min_size=3, max_size=3),
    st.lists(coords, min_size=3, max_size=3),
    st.floats(0.0, 10.0),
)
def test_rigid_world_point_property(
    w: list[float],
    a: tuple[float, float, float],
    b: tuple[float, float, float],
    ta: list[float],
    tb: list[float],
    d: float,
) -> None:
    world_point = np.asarray(w)
    sense, spray = Pose.from_attitude(0.0, *a, translation=ta), Pose.from_attitude(1.0, *b, translation=tb)
    arm = nozzle_lever_arm(d)
    seen = sense.world_T_body.inverse().apply(world_point[None, :])
    expected = (spray.world_T_body @ arm).inverse().apply(world_point[None, :])
    np.testing.assert_allclose(correct("rigid", seen, sense, spray, arm), expected, atol=1e-9)


# ---------------------------------------------------------------- Pose and bad input


def test_pose_attitude_round_trip() -> None:
    pose = Pose.from_attitude(3.0, 2.32, 12.04, 136.16, (1.0, 2.0, 3.0))
    np.testing.assert_allclose(pose.attitude_deg, (2.32, 12.04, 136.16), atol=1e-12)
    assert pose.world_T_body.parent == WORLD_FRAME
    assert pose.world_T_body.child == BODY_FRAME
    with pytest.raises(AttributeError):
        pose.time_s = 4.0  # type: ignore[misc]


def test_model_names() -> None:
    assert MODEL_NAMES == ("paper", "so3", "rigid")


@pytest.mark.parametrize(
    ("points", "match"),
    [
        ([[0.0, 0.0]], r"shape \(N, 3\)"),
        ([1.0, 2.0, 3.0], r"shape \(N, 3\)"),
        ([[0.0, 0.0, 0.0], [0.0, np.nan, 1.0]], "NaN or inf, first at row 1"),
        ([[np.inf, 0.0, 0.0]], "NaN or inf, first at row 0"),
        ([["a", "b", "c"]], "not a numeric array"),
    ],
)
def test_bad_points_raise(points, match) -> None:
    with pytest.raises(InvalidPointsError, match=match):
        correct_points(points, 1.0, 2.0, 3.0)
    p = Pose.from_attitude(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(InvalidPointsError, match="points_body"):
        correct("rigid", points, p, p, ARM)


def test_bad_angles_and_model_raise() -> None:
    with pytest.raises(ConfigError, match="d_pitch"):
        correct_points([[1.0, 2.0, 3.0]], 0.0, np.nan, 0.0)
    p = Pose.from_attitude(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ConfigError, match="unknown correction model 'Paper'"):
        correct("Paper", [[1.0, 2.0, 3.0]], p, p, ARM)


def test_bad_pose_and_lever_arm_raise() -> None:
    with pytest.raises(ConfigError, match="orthonormal"):
        Pose(0.0, np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(ConfigError, match="3 elements"):
        Pose(0.0, np.eye(3), np.zeros(2))
    with pytest.raises(ConfigError, match="time_s"):
        Pose(np.nan, np.eye(3), np.zeros(3))
    with pytest.raises(ConfigError, match="translation holds NaN or inf"):
        Pose(0.0, np.eye(3), np.array([0.0, np.inf, 0.0]))
    p = Pose.from_attitude(0.0, 0.0, 0.0, 0.0)
    wrong = Transform("velodyne", "nozzle")
    with pytest.raises(ConfigError, match="parent frame 'base_link'"):
        correct("rigid", [[1.0, 2.0, 3.0]], p, p, wrong)
