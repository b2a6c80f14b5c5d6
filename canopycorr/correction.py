"""Canopy point correction between sensing and spraying: the study's model and two exact ones.

A canopy point is measured in ``base_link`` at sensing time; the nozzle reaches the tree a
sensor-to-nozzle distance later, when the vehicle's attitude (and position) have changed. Each
model predicts where the point lies in the nozzle frame at spraying time:

* ``"paper"``: the study's equations (3)-(5) applied to Euler-angle differences
  (:func:`correct_points`). The study assumes the nozzle passes exactly through the sensing pose.
* ``"so3"``: the same premise, but the attitude change is the relative rotation of the two INS
  attitudes composed on SO(3): ``spray_R_sense = R_world_body(spray)^T @ R_world_body(sense)``
  (:func:`relative_rotation`). Yaw wrap-around needs no special case: the matrices carry it.
* ``"rigid"``: ``so3`` plus translation: the nozzle's actual pose at spraying time from the
  vehicle's world pose (GNSS track, height change on the slope) and the ``base_link_T_nozzle``
  lever arm: ``p_nozzle = (world_T_body(spray) @ body_T_nozzle)^-1 @ world_T_body(sense) @ p_body``.

INS attitude convention (see :mod:`canopycorr.frames`): yaw = heading about z (up), clockwise from
true north, degrees 0..360; pitch about y (left), positive nose up; roll about x (forward),
positive right side down; ``R_world_body = Rz(90 - yaw) Ry(-pitch) Rx(roll)`` in ENU/FLU.

The no-correction prediction is ``points_body`` itself.

Paper versus so3: for a pure pitch or pure yaw change from level, the two coincide exactly. For a
pure roll change d_roll the study's equations rotate by ``Rx(+d_roll)`` while the relative rotation
of the two attitudes in the convention above is ``Rx(-d_roll)``; the ``paper`` model keeps the
study's sign, as printed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from canopycorr.checks import as_coords
from canopycorr.errors import ConfigError
from canopycorr.frames import (
    BODY_FRAME,
    WORLD_FRAME,
    Transform,
    attitude_to_matrix,
    matrix_to_attitude,
    rot_x,
    rot_y,
    rot_z,
    wrap_deg,
)

FloatArray = NDArray[np.float64]

MODEL_PAPER = "paper"
MODEL_SO3 = "so3"
MODEL_RIGID = "rigid"
MODEL_NAMES = (MODEL_PAPER, MODEL_SO3, MODEL_RIGID)
#: The model a replay uses unless told otherwise: the one that follows the canopy on a slope
#: (rotation and the nozzle's translation); ``paper`` is kept for parity with the study.
DEFAULT_MODEL = MODEL_RIGID


def _finite_angle(value: float, name: str) -> float:
    v = float(value)
    if not np.isfinite(v):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return v


def correct_points(
    points: ArrayLike, d_roll: float, d_pitch: float, d_yaw: float, *, degrees: bool = True
) -> FloatArray:
    """The study's correction, equations (3)-(5), exactly as printed; returns (N, 3).

    With (r, p, w) = (d_roll, d_pitch, d_yaw) and P = (x, y, z)::

        s3 = x cos w - y sin w          s1 = y cos w + x sin w
        s2 = sin p * s3 - z cos p
        Pc_x = cos p * s3 + z sin p
        Pc_y = cos r * s1 + sin r * s2
        Pc_z = sin r * s1 - cos r * s2

    As matrices this is ``Pc = Rx(r) @ Ry(p) @ Rz(w) @ P``. The study's equation (1) prints the
    product in the order Rz Ry Rx; that order does not reproduce the study's own simulation,
    equations (3)-(5) do, so they are what this function implements.

    The angles are Euler-angle differences (spray minus sense); pass the yaw difference wrapped
    (:func:`canopycorr.frames.wrap_deg`), as :func:`correct` does.
    """
    p_in = as_coords(points, "points", 3)
    angles = [
        _finite_angle(d_roll, "d_roll"),
        _finite_angle(d_pitch, "d_pitch"),
        _finite_angle(d_yaw, "d_yaw"),
    ]
    r, p, w = np.deg2rad(angles) if degrees else np.asarray(angles)
    x, y, z = p_in[:, 0], p_in[:, 1], p_in[:, 2]
    cr, sr, cp, sp, cw, sw = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(w), np.sin(w)
    s3 = x * cw - y * sw
    s1 = y * cw + x * sw
    s2 = sp * s3 - z * cp
    out = np.empty_like(p_in)
    out[:, 0] = cp * s3 + z * sp
    out[:, 1] = cr * s1 + sr * s2
    out[:, 2] = sr * s1 - cr * s2
    return out


def paper_matrix(d_roll: float, d_pitch: float, d_yaw: float, *, degrees: bool = True) -> FloatArray:
    """The 3x3 matrix of :func:`correct_points`: ``Rx(r) @ Ry(p) @ Rz(w)``."""
    angles = np.array([d_roll, d_pitch, d_yaw], dtype=np.float64)
    r, p, w = np.deg2rad(angles) if degrees else angles
    return rot_x(r) @ rot_y(p) @ rot_z(w)


def relative_rotation(rotation_sense: ArrayLike, rotation_spray: ArrayLike) -> FloatArray:
    """``spray_R_sense = R_world_body(spray)^T @ R_world_body(sense)``, shape (..., 3, 3).

    It maps a world-fixed point's body coordinates at sensing time to its body coordinates at
    spraying time (translation aside): ``p_spray = spray_R_sense @ p_sense``. Vectorised over
    leading axes.
    """
    r_sense = np.asarray(rotation_sense, dtype=np.float64)
    r_spray = np.asarray(rotation_spray, dtype=np.float64)
    return np.swapaxes(r_spray, -1, -2) @ r_sense


@dataclass(frozen=True, eq=False)
class Pose:
    """The vehicle's pose at one time: ``R_world_body`` and the world (ENU) position of base_link."""

    time_s: float
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    translation: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        # Transform validates the rotation (orthonormal, det +1) and the translation's shape.
        try:
            t = Transform(WORLD_FRAME, BODY_FRAME, self.rotation, self.translation)
        except ValueError as exc:
            raise ConfigError(f"Pose at t={self.time_s!r}: {exc}") from None
        if not np.isfinite(self.time_s):
            raise ConfigError(f"Pose.time_s must be finite, got {self.time_s!r}")
        object.__setattr__(self, "time_s", float(self.time_s))
        object.__setattr__(self, "rotation", t.rotation)
        object.__setattr__(self, "translation", t.translation)

    @classmethod
    def from_attitude(
        cls,
        time_s: float,
        roll_deg: float,
        pitch_deg: float,
        yaw_deg: float,
        translation: ArrayLike = (0.0, 0.0, 0.0),
    ) -> Pose:
        """A pose from INS attitude in degrees (module convention) and an ENU position."""
        rotation = attitude_to_matrix(roll_deg, pitch_deg, yaw_deg)
        return cls(float(time_s), rotation, np.asarray(translation, dtype=np.float64))

    @property
    def attitude_deg(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in degrees, yaw in [0, 360)."""
        r, p, y = matrix_to_attitude(self.rotation)
        return float(r), float(p), float(y)

    @property
    def world_T_body(self) -> Transform:
        return Transform(WORLD_FRAME, BODY_FRAME, self.rotation, self.translation)


def attitude_difference(pose_sense: Pose, pose_spray: Pose) -> tuple[float, float, float]:
    """Euler differences spray minus sense (d_roll, d_pitch, d_yaw) in degrees, each wrapped to [-180, 180).

    This is the study's attitude change (step 5 of its method), with yaw 359 -> 1 giving +2.
    """
    r0, p0, y0 = pose_sense.attitude_deg
    r1, p1, y1 = pose_spray.attitude_deg
    d = wrap_deg(np.array([r1 - r0, p1 - p0, y1 - y0]))
    return float(d[0]), float(d[1]), float(d[2])


def nozzle_T_body_sense(pose_sense: Pose, pose_spray: Pose, body_T_nozzle: Transform) -> Transform:
    """``nozzle(spray)_T_body(sense) = (world_T_body(spray) @ body_T_nozzle)^-1 @ world_T_body(sense)``."""
    if body_T_nozzle.parent != BODY_FRAME:
        raise ConfigError(f"body_T_nozzle must have parent frame {BODY_FRAME!r}, got {body_T_nozzle.name!r}")
    world_T_nozzle = pose_spray.world_T_body @ body_T_nozzle
    return world_T_nozzle.inverse() @ pose_sense.world_T_body


def correct(
    model: str,
    points_body: ArrayLike,
    pose_sense: Pose,
    pose_spray: Pose,
    body_T_nozzle: Transform,
) -> FloatArray:
    """Predict canopy points in the nozzle frame at spraying time with the named model; (N, 3).

    ``points_body`` are the canopy points in base_link at sensing time. ``"paper"`` and ``"so3"``
    take the study's premise that the nozzle passes exactly through the sensing pose, so they do
    not use ``body_T_nozzle``; ``"rigid"`` uses it and both poses' translations.
    """
    p = as_coords(points_body, "points_body", 3)
    if model == MODEL_PAPER:
        d_roll, d_pitch, d_yaw = attitude_difference(pose_sense, pose_spray)
        return correct_points(p, d_roll, d_pitch, d_yaw)
    if model == MODEL_SO3:
        r_rel = relative_rotation(pose_sense.rotation, pose_spray.rotation)
        return p @ r_rel.T
    if model == MODEL_RIGID:
        return nozzle_T_body_sense(pose_sense, pose_spray, body_T_nozzle).apply(p)
    raise ConfigError(f"unknown correction model {model!r}; expected one of {MODEL_NAMES}")
