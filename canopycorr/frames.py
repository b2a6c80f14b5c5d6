"""Frames, rotation conventions and rigid transforms shared by the whole toolkit.

Conventions (the one place they are defined; docs/architecture.md repeats them):

* **world**: a local tangent plane, ENU: x east, y north, z up, metres, origin at a reference
  latitude/longitude/altitude (see :mod:`canopycorr.geodesy`).
* **body** (``base_link``, the vehicle and the INS): FLU: x forward (direction of travel, i.e. along
  the row), y left, z up. This is the study's *method frame* (x along the row, y across, z up).
* **lidar**: the VLP-16's own frame as velodyne-decoder reports it (x forward of the sensor, y left,
  z up the spin axis).
* **INS attitude** (Inertial Labs, NMEA ``$PASHR``): ``yaw`` = heading in degrees clockwise from
  true north, 0..360; ``pitch`` positive nose up; ``roll`` positive right side down. Angles at every
  interface of this package are degrees unless a name says ``_rad``.

With these, ``R_world_body = Rz(90 deg - yaw) @ Ry(-pitch) @ Rx(roll)`` (ENU/FLU), which is the same
rotation as the aviation ``Rz(yaw) Ry(pitch) Rx(roll)`` in NED/FRD.

Transforms are named ``parent_T_child``: ``parent_T_child.apply(p_child)`` gives the point in the
parent frame, and ``a_T_b @ b_T_c == a_T_c``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

WORLD_FRAME = "world"
BODY_FRAME = "base_link"
LIDAR_FRAME = "velodyne"
INS_FRAME = "ins"


def nozzle_frame(distance_m: float) -> str:
    """Frame name of the nozzle set ``distance_m`` behind the LiDAR."""
    return f"nozzle_{distance_m:.2f}m"


def rot_x(angle_rad: ArrayLike) -> FloatArray:
    """Right-handed rotation matrices about x; shape (..., 3, 3) for angles of shape (...)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    return np.stack(
        [np.stack([one, zero, zero], -1), np.stack([zero, c, -s], -1), np.stack([zero, s, c], -1)], -2
    )


def rot_y(angle_rad: ArrayLike) -> FloatArray:
    """Right-handed rotation matrices about y; shape (..., 3, 3)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    return np.stack(
        [np.stack([c, zero, s], -1), np.stack([zero, one, zero], -1), np.stack([-s, zero, c], -1)], -2
    )


def rot_z(angle_rad: ArrayLike) -> FloatArray:
    """Right-handed rotation matrices about z; shape (..., 3, 3)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    return np.stack(
        [np.stack([c, -s, zero], -1), np.stack([s, c, zero], -1), np.stack([zero, zero, one], -1)], -2
    )


def attitude_to_matrix(roll_deg: ArrayLike, pitch_deg: ArrayLike, yaw_deg: ArrayLike) -> FloatArray:
    """INS attitude (degrees, module convention) -> ``R_world_body`` (ENU <- FLU), shape (..., 3, 3)."""
    r = np.deg2rad(np.asarray(roll_deg, dtype=np.float64))
    p = np.deg2rad(np.asarray(pitch_deg, dtype=np.float64))
    y = np.deg2rad(np.asarray(yaw_deg, dtype=np.float64))
    return rot_z(np.pi / 2 - y) @ rot_y(-p) @ rot_x(r)


def matrix_to_attitude(r_world_body: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Inverse of :func:`attitude_to_matrix`: (roll, pitch, yaw) in degrees, yaw in [0, 360)."""
    m = np.asarray(r_world_body, dtype=np.float64)
    # m = Rz(a) Ry(b) Rx(c) with a = 90deg - yaw, b = -pitch, c = roll.
    b = -np.arcsin(np.clip(m[..., 2, 0], -1.0, 1.0))
    c = np.arctan2(m[..., 2, 1], m[..., 2, 2])
    a = np.arctan2(m[..., 1, 0], m[..., 0, 0])
    yaw = np.mod(90.0 - np.rad2deg(a), 360.0)
    return np.rad2deg(c), np.rad2deg(-b), yaw


def wrap_deg(angle_deg: ArrayLike) -> FloatArray:
    """Wrap angles to [-180, 180) degrees, e.g. a yaw difference 1 - 359 -> +2."""
    return np.mod(np.asarray(angle_deg, dtype=np.float64) + 180.0, 360.0) - 180.0


#: ``np.allclose(m @ m.T, I, atol=1e-9)``'s bounds: atol + rtol * |I| (rtol 1e-5), off and on
#: the diagonal.
_OFF_TOL = 1e-9
_DIAG_TOL = 1e-9 + 1e-5


def _as_matrix(rotation: ArrayLike) -> FloatArray:
    m = np.array(rotation, dtype=np.float64)  # a private copy, made read-only by Transform
    if m.shape != (3, 3):
        raise ValueError(f"rotation must be a 3x3 matrix, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise ValueError("rotation holds NaN or inf")
    # np.allclose(m @ m.T, I) and the determinant's sign, on Python floats: the same checks at a
    # fifth of the per-call cost of NumPy's small-array calls (a tree builds a few dozen transforms).
    r = m.tolist()
    for i in range(3):
        for j in range(i, 3):
            d = r[i][0] * r[j][0] + r[i][1] * r[j][1] + r[i][2] * r[j][2]
            if not (abs(d - 1.0) <= _DIAG_TOL if i == j else abs(d) <= _OFF_TOL):
                raise ValueError("rotation must be orthonormal with determinant +1")
    (a, b, c), (d, e, f), (g, h, k) = r
    if a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g) < 0:
        raise ValueError("rotation must be orthonormal with determinant +1")
    return m


@dataclass(frozen=True)
class Transform:
    """A rigid transform ``parent_T_child``: p_parent = rotation @ p_child + translation."""

    parent: str
    child: str
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    translation: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        r = _as_matrix(self.rotation)
        t = np.array(self.translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,):
            raise ValueError(f"translation must have 3 elements, got {t.shape}")
        if not np.isfinite(t).all():
            raise ValueError(f"translation holds NaN or inf: {t.tolist()}")
        r.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)

    def __eq__(self, other: object) -> bool:
        """Exact equality of frame names and values (the generated one cannot compare arrays)."""
        if not isinstance(other, Transform):
            return NotImplemented
        return (
            self.parent == other.parent
            and self.child == other.child
            and bool(np.array_equal(self.rotation, other.rotation))
            and bool(np.array_equal(self.translation, other.translation))
        )

    def __hash__(self) -> int:
        return hash((self.parent, self.child, self.rotation.tobytes(), self.translation.tobytes()))

    @property
    def name(self) -> str:
        return f"{self.parent}_T_{self.child}"

    def apply(self, points_child: ArrayLike) -> FloatArray:
        """Map (N, 3) points from the child frame into the parent frame."""
        p = np.asarray(points_child, dtype=np.float64)
        return p @ self.rotation.T + self.translation

    def inverse(self) -> Transform:
        rt = self.rotation.T
        return Transform(self.child, self.parent, rt, -rt @ self.translation)

    def __matmul__(self, other: Transform) -> Transform:
        if self.child != other.parent:
            raise ValueError(f"cannot compose {self.name} @ {other.name}: frames do not chain")
        return Transform(
            self.parent,
            other.child,
            self.rotation @ other.rotation,
            self.rotation @ other.translation + self.translation,
        )

    def as_matrix(self) -> FloatArray:
        """4x4 homogeneous matrix."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m


def study_mount(height_m: float = 0.0) -> Transform:
    """``base_link_T_velodyne`` of the study: the sensor on its side.

    The raw cloud is turned 90 deg counter-clockwise about z, then 90 deg clockwise about y, which
    stands the tree upright (method.md). The spin axis then points backwards along the row and the
    scan plane is the vertical plane across the row. ``height_m`` is the LiDAR's offset above the
    body origin (0 when the INS and LiDAR share one frame, as in the study).
    """
    rotation = rot_y(np.deg2rad(-90.0)) @ rot_z(np.deg2rad(90.0))
    return Transform(BODY_FRAME, LIDAR_FRAME, rotation, np.array([0.0, 0.0, height_m]))


def nozzle_lever_arm(distance_m: float, lateral_m: float = 0.0, vertical_m: float = 0.0) -> Transform:
    """``base_link_T_nozzle``: a nozzle ``distance_m`` behind the body origin, axes parallel to it."""
    return Transform(
        BODY_FRAME, nozzle_frame(distance_m), np.eye(3), np.array([-distance_m, lateral_m, vertical_m])
    )
