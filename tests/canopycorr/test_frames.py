"""Tests of the frame conventions: rotations, INS attitude, Transform algebra, the study mount."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from canopycorr.frames import (
    BODY_FRAME,
    LIDAR_FRAME,
    WORLD_FRAME,
    Transform,
    attitude_to_matrix,
    matrix_to_attitude,
    nozzle_frame,
    nozzle_lever_arm,
    rot_x,
    rot_y,
    rot_z,
    study_mount,
    wrap_deg,
)

EAST, NORTH, UP = np.eye(3)
FORWARD, LEFT, BODY_UP = np.eye(3)

rolls = st.floats(-179.0, 179.0)
pitches = st.floats(-89.0, 89.0)
yaws = st.floats(0.0, 360.0, exclude_max=True)
vectors = st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3)


def is_rotation(m: np.ndarray) -> bool:
    return bool(np.allclose(m @ m.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(m), 1.0))


# ---------------------------------------------------------------- elementary rotations


def test_elementary_rotations_quarter_turns() -> None:
    q = math.pi / 2
    np.testing.assert_allclose(rot_x(q) @ LEFT, BODY_UP, atol=1e-15)  # y -> z
    np.testing.assert_allclose(rot_y(q) @ BODY_UP, FORWARD, atol=1e-15)  # z -> x
    np.testing.assert_allclose(rot_z(q) @ FORWARD, LEFT, atol=1e-15)  # x -> y


def test_elementary_rotations_vectorise() -> None:
    a = np.linspace(-3, 3, 8).reshape(2, 4)
    for rot in (rot_x, rot_y, rot_z):
        m = rot(a)
        assert m.shape == (2, 4, 3, 3)
        assert all(is_rotation(x) for x in m.reshape(-1, 3, 3))
        np.testing.assert_allclose(m[1, 2], rot(a[1, 2]), atol=0)


# ---------------------------------------------------------------- INS attitude convention


@pytest.mark.parametrize(
    ("yaw", "forward_in_world"),
    [(0.0, NORTH), (90.0, EAST), (180.0, -NORTH), (270.0, -EAST), (360.0, NORTH)],
)
def test_yaw_is_heading_clockwise_from_north(yaw, forward_in_world) -> None:
    np.testing.assert_allclose(attitude_to_matrix(0.0, 0.0, yaw) @ FORWARD, forward_in_world, atol=1e-15)
    # body z stays up under a pure heading
    np.testing.assert_allclose(attitude_to_matrix(0.0, 0.0, yaw) @ BODY_UP, UP, atol=1e-15)


def test_pitch_positive_is_nose_up() -> None:
    forward = attitude_to_matrix(0.0, 10.0, 90.0) @ FORWARD
    np.testing.assert_allclose(
        forward, [math.cos(math.radians(10)), 0.0, math.sin(math.radians(10))], atol=1e-15
    )


def test_roll_positive_is_right_side_down() -> None:
    right = attitude_to_matrix(10.0, 0.0, 0.0) @ -LEFT
    assert right[2] == pytest.approx(-math.sin(math.radians(10)), abs=1e-15)
    assert right[0] == pytest.approx(math.cos(math.radians(10)), abs=1e-15)  # right of north-facing is east


@settings(max_examples=200, deadline=None)
@given(rolls, pitches, yaws)
def test_enu_flu_equals_aviation_ned_frd(roll, pitch, yaw) -> None:
    # The module docstring: the same rotation as the aviation Rz(yaw) Ry(pitch) Rx(roll) in NED/FRD.
    r, p, y = (math.radians(a) for a in (roll, pitch, yaw))
    ned_frd = rot_z(y) @ rot_y(p) @ rot_x(r)
    enu_from_ned = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    frd_from_flu = np.diag([1.0, -1.0, -1.0])
    np.testing.assert_allclose(
        attitude_to_matrix(roll, pitch, yaw), enu_from_ned @ ned_frd @ frd_from_flu, atol=1e-12
    )


@settings(max_examples=300, deadline=None)
@given(rolls, pitches, yaws)
def test_attitude_round_trip(roll, pitch, yaw) -> None:
    m = attitude_to_matrix(roll, pitch, yaw)
    assert is_rotation(m)
    r2, p2, y2 = matrix_to_attitude(m)
    assert float(r2) == pytest.approx(roll, abs=1e-9)
    assert float(p2) == pytest.approx(pitch, abs=1e-9)
    assert abs(float(wrap_deg(float(y2) - yaw))) < 1e-9
    assert 0.0 <= float(y2) < 360.0


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_matrix_round_trip_from_any_rotation(seed) -> None:
    m = Rotation.random(rng=np.random.default_rng(seed)).as_matrix()
    np.testing.assert_allclose(attitude_to_matrix(*matrix_to_attitude(m)), m, atol=1e-9)


def test_attitude_vectorises() -> None:
    roll, pitch, yaw = np.array([1.0, -2.0, 3.0]), np.array([4.0, 5.0, -6.0]), np.array([350.0, 0.5, 180.0])
    m = attitude_to_matrix(roll, pitch, yaw)
    assert m.shape == (3, 3, 3)
    np.testing.assert_allclose(m[2], attitude_to_matrix(3.0, -6.0, 180.0), atol=0)
    back = matrix_to_attitude(m)
    np.testing.assert_allclose(back[0], roll, atol=1e-12)
    np.testing.assert_allclose(back[1], pitch, atol=1e-12)
    np.testing.assert_allclose(back[2], yaw, atol=1e-10)


@pytest.mark.parametrize(
    ("angle", "wrapped"),
    [
        (2.0, 2.0),
        (1.0 - 359.0, 2.0),
        (359.0 - 1.0, -2.0),
        (180.0, -180.0),
        (-180.0, -180.0),
        (540.0, -180.0),
        (359.5, -0.5),
        (-720.25, -0.25),
    ],
)
def test_wrap_deg(angle, wrapped) -> None:
    assert float(wrap_deg(angle)) == pytest.approx(wrapped, abs=1e-12)


# ---------------------------------------------------------------- study mount and nozzles


def test_study_mount_maps_spin_axis_backwards() -> None:
    mount = study_mount()
    assert (mount.parent, mount.child) == (BODY_FRAME, LIDAR_FRAME)
    assert is_rotation(mount.rotation)
    np.testing.assert_allclose(mount.rotation @ [0.0, 0.0, 1.0], -FORWARD, atol=1e-15)
    # the scan plane (lidar x-y) becomes the vertical plane across the row (body y-z)
    np.testing.assert_allclose(mount.rotation @ [1.0, 0.0, 0.0], LEFT, atol=1e-15)
    np.testing.assert_allclose(mount.rotation @ [0.0, 1.0, 0.0], -BODY_UP, atol=1e-15)
    # a return at lidar azimuth 180 deg (-x) lies on the vehicle's right, where the target row is
    np.testing.assert_allclose(mount.apply([[-2.5, 0.0, 0.0]]), [[0.0, -2.5, 0.0]], atol=1e-15)


def test_study_mount_is_the_papers_two_turns() -> None:
    # turn the raw cloud 90 deg counter-clockwise about z, then 90 deg clockwise about y
    pts = np.random.default_rng(3).normal(size=(10, 3))
    step1 = pts @ rot_z(math.pi / 2).T
    step2 = step1 @ rot_y(-math.pi / 2).T
    np.testing.assert_allclose(study_mount().apply(pts), step2, atol=1e-15)
    np.testing.assert_allclose(study_mount(1.7).translation, [0.0, 0.0, 1.7])


def test_nozzle_lever_arm_and_name() -> None:
    arm = nozzle_lever_arm(2.44, lateral_m=-0.3, vertical_m=0.1)
    assert arm.parent == BODY_FRAME
    assert arm.child == nozzle_frame(2.44) == "nozzle_2.44m"
    assert arm.name == "base_link_T_nozzle_2.44m"
    np.testing.assert_array_equal(arm.translation, [-2.44, -0.3, 0.1])
    np.testing.assert_array_equal(arm.rotation, np.eye(3))
    # a point at the nozzle's origin is 2.44 m behind base_link
    np.testing.assert_allclose(arm.apply([[0.0, 0.0, 0.0]]), [[-2.44, -0.3, 0.1]])


# ---------------------------------------------------------------- Transform algebra


def random_transform(seed: int, parent: str, child: str) -> Transform:
    rng = np.random.default_rng(seed)
    return Transform(parent, child, Rotation.random(rng=rng).as_matrix(), rng.normal(scale=10.0, size=3))


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), vectors)
def test_transform_compose_apply_inverse(seed, v) -> None:
    a_T_b = random_transform(seed, "a", "b")
    b_T_c = random_transform(seed + 1, "b", "c")
    c_T_d = random_transform(seed + 2, "c", "d")
    p = np.asarray([v])
    a_T_c = a_T_b @ b_T_c
    assert (a_T_c.parent, a_T_c.child) == ("a", "c")
    np.testing.assert_allclose(a_T_c.apply(p), a_T_b.apply(b_T_c.apply(p)), atol=1e-9)
    np.testing.assert_allclose(
        ((a_T_b @ b_T_c) @ c_T_d).as_matrix(), (a_T_b @ (b_T_c @ c_T_d)).as_matrix(), atol=1e-9
    )
    np.testing.assert_allclose(a_T_c.as_matrix(), a_T_b.as_matrix() @ b_T_c.as_matrix(), atol=1e-9)
    b_T_a = a_T_b.inverse()
    assert (b_T_a.parent, b_T_a.child) == ("b", "a")
    np.testing.assert_allclose(b_T_a.apply(a_T_b.apply(p)), p, atol=1e-9)
    np.testing.assert_allclose((a_T_b @ b_T_a).as_matrix(), np.eye(4), atol=1e-12)
    np.testing.assert_allclose((b_T_a @ a_T_b).as_matrix(), np.eye(4), atol=1e-12)


def test_transform_apply_exact() -> None:
    t = Transform(WORLD_FRAME, BODY_FRAME, rot_z(math.pi / 2), np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(
        t.apply([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]), [[1.0, 3.0, 3.0], [1.0, 2.0, 3.0]], atol=1e-15
    )
    np.testing.assert_allclose(t.inverse().apply([[1.0, 3.0, 3.0]]), [[1.0, 0.0, 0.0]], atol=1e-15)
    identity = Transform("a", "b")
    np.testing.assert_array_equal(identity.as_matrix(), np.eye(4))


def test_transform_refuses_frames_that_do_not_chain() -> None:
    with pytest.raises(ValueError, match="cannot compose a_T_b @ c_T_d: frames do not chain"):
        _ = Transform("a", "b") @ Transform("c", "d")


@pytest.mark.parametrize(
    ("rotation", "translation", "match"),
    [
        (np.eye(2), np.zeros(3), "3x3"),
        (np.diag([1.0, 1.0, -1.0]), np.zeros(3), "determinant"),
        (2 * np.eye(3), np.zeros(3), "orthonormal"),
        (np.full((3, 3), np.nan), np.zeros(3), "NaN"),
        (np.eye(3), np.zeros(4), "3 elements"),
        (np.eye(3), [0.0, np.inf, 0.0], "NaN or inf"),
    ],
)
def test_transform_bad_values(rotation, translation, match) -> None:
    with pytest.raises(ValueError, match=match):
        Transform("a", "b", rotation, translation)


def test_transform_equality_hash_and_immutability() -> None:
    r = rot_z(0.3)
    t = np.array([1.0, 2.0, 3.0])
    a = Transform("a", "b", r, t)
    b = Transform("a", "b", r.copy(), t.copy())
    assert a == b and hash(a) == hash(b)
    assert a != Transform("a", "c", r, t)
    assert a != Transform("a", "b", r, t + 1e-12)
    assert len({a, b, nozzle_lever_arm(2.44)}) == 2
    t[0] = 99.0  # the caller's array is not shared
    assert a.translation[0] == 1.0
    with pytest.raises(ValueError, match="read-only"):
        a.rotation[0, 0] = 5.0
    with pytest.raises(AttributeError):
        a.parent = "x"  # type: ignore[misc]
