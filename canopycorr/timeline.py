"""INS timeline: attitude and position at any covered time, along-track distance, time after d metres.

Built from INS samples (time, roll, pitch, yaw, lat, lon, alt). Attitude is interpolated by slerp
between samples, position linearly in a local ENU tangent plane (:mod:`canopycorr.geodesy`), and
the along-track distance is the cumulative 3D arc length of the ENU track.

Rules that keep results honest:

* strict input: equal lengths, finite values, strictly increasing times, at least two samples;
* never extrapolate: a query outside ``[t_start, t_end]`` raises :class:`OutOfCoverageError`;
* a query strictly inside a gap between samples longer than ``max_gap_s`` raises
  :class:`InsGapError` (queries exactly on a sample at a gap's edge are fine);
* bulk queries (:meth:`InsTimeline.poses_at`) evaluate slerp once per unique time (or per grid
  node of a fixed step) and index into the result, never once per point.

Stationary vehicle: the distance stays flat while the vehicle stands. :meth:`time_at_distance`
returns the *first* time the distance is reached, so a vehicle that stops right after travelling d
gets the time it arrived, not the time it left. GNSS noise while standing still adds spurious arc
length; ``min_step_m`` (default 0, the exact arc length) makes the odometer count only moves of at
least that many metres from the last counted position.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

from canopycorr.checks import as_coords, as_vector
from canopycorr.correction import Pose, attitude_difference
from canopycorr.errors import (
    ConfigError,
    InsGapError,
    InsTimelineError,
    NonMonotonicTimeError,
    OutOfCoverageError,
)
from canopycorr.frames import attitude_to_matrix, matrix_to_attitude
from canopycorr.geodesy import LocalTangentPlane

FloatArray = NDArray[np.float64]

STUDY_DISTANCES_M = (2.44, 4.88, 7.32)
"""Sensor-to-nozzle distances of the study (8, 16, 24 ft)."""
STUDY_SPEED_MPS = 4.5 / 3.6
"""The study's assumed constant speed, 4.5 km/h = 1.25 m/s."""
STUDY_QUOTED_DELAYS_S = (1.940, 3.900, 5.860)
"""Delays the study quotes for its distances; d / v at 4.5 km/h gives 1.952, 3.904, 5.856 s."""
VLP16_FIRING_SEQUENCE_S = 55.296e-6
"""Duration of one VLP-16 firing sequence (16 lasers), a natural pose grid step for deskew."""
TIME_AFTER_METHODS = ("track", "constant_speed")
MIN_SAMPLES = 2
DEFAULT_MAX_GAP_S = 0.2


def _as_1d(values: ArrayLike, name: str) -> FloatArray:
    """A 1-D array of finite INS values, or :class:`InsTimelineError` naming the first bad sample."""
    return as_vector(values, name, error=InsTimelineError, unit="sample")


def _cumulative_distance(t: FloatArray, position: FloatArray, min_step_m: float) -> FloatArray:
    """Cumulative 3D arc length; with ``min_step_m`` > 0 only moves of that size are counted."""
    steps = np.linalg.norm(np.diff(position, axis=0), axis=1)
    if min_step_m <= 0.0:
        return np.concatenate([[0.0], np.cumsum(steps)])
    counted = [0]
    total = [0.0]
    last = position[0]
    for i in range(1, len(position)):
        step = float(np.linalg.norm(position[i] - last))
        if step >= min_step_m:
            counted.append(i)
            total.append(total[-1] + step)
            last = position[i]
    idx = np.asarray(counted)
    # between counted samples the distance grows linearly in time; after the last it holds.
    return np.interp(t, t[idx], np.asarray(total))


@dataclass(frozen=True)
class AttitudeChange:
    """Attitude change between sensing at ``t_ref_s`` and the nozzle ``distance_m`` behind passing."""

    distance_m: float
    t_ref_s: float
    t_spray_s: float
    attitude_ref: tuple[float, float, float]
    attitude_spray: tuple[float, float, float]
    d_roll_deg: float
    d_pitch_deg: float
    d_yaw_deg: float

    @property
    def delay_s(self) -> float:
        return self.t_spray_s - self.t_ref_s


@dataclass(frozen=True, eq=False, init=False)
class InsTimeline:
    """INS samples as a queryable timeline (see the module docstring for the rules).

    ``t_s`` strictly increasing seconds; ``roll_deg``, ``pitch_deg``, ``yaw_deg`` in the INS
    convention of :mod:`canopycorr.frames`; ``position_enu`` (M, 3) metres of base_link in the world
    frame. ``distance_m`` is derived: the cumulative 3D arc length of ``position_enu``, unless
    given (``distance_m=``: a caller that keeps one odometer running over a rolling window of
    samples, e.g. a live stream, whose distances must stay continuous from window to window).
    """

    t_s: FloatArray
    roll_deg: FloatArray
    pitch_deg: FloatArray
    yaw_deg: FloatArray
    position_enu: FloatArray
    max_gap_s: float
    origin: LocalTangentPlane | None
    min_step_m: float
    distance_m: FloatArray = field(repr=False)
    _slerp: Slerp = field(repr=False)
    _gap_after: NDArray[np.bool_] = field(repr=False)

    def __init__(
        self,
        t_s: ArrayLike,
        roll_deg: ArrayLike,
        pitch_deg: ArrayLike,
        yaw_deg: ArrayLike,
        position_enu: ArrayLike,
        *,
        max_gap_s: float = DEFAULT_MAX_GAP_S,
        origin: LocalTangentPlane | None = None,
        min_step_m: float = 0.0,
        distance_m: ArrayLike | None = None,
    ) -> None:
        t = _as_1d(t_s, "t_s")
        roll = _as_1d(roll_deg, "roll_deg")
        pitch = _as_1d(pitch_deg, "pitch_deg")
        yaw = _as_1d(yaw_deg, "yaw_deg")
        pos = as_coords(position_enu, "position_enu", 3, error=InsTimelineError, unit="sample")
        for name, a in (("roll_deg", roll), ("pitch_deg", pitch), ("yaw_deg", yaw), ("position_enu", pos)):
            if len(a) != len(t):
                raise InsTimelineError(f"length mismatch: t_s has {len(t)} samples, {name} has {len(a)}")
        if len(t) < MIN_SAMPLES:
            raise InsTimelineError(f"need at least {MIN_SAMPLES} INS samples, got {len(t)}")
        dt = np.diff(t)
        if (dt <= 0).any():
            i = int(np.flatnonzero(dt <= 0)[0])
            kind = "duplicate" if dt[i] == 0 else "decreasing"
            raise NonMonotonicTimeError(
                f"t_s: {kind} time at sample {i + 1}: {float(t[i + 1])!r} after {float(t[i])!r} "
                "(times must strictly increase)"
            )
        if np.abs(pitch).max() > 90.0:
            i = int(np.argmax(np.abs(pitch) > 90.0))
            raise InsTimelineError(f"pitch_deg: {pitch[i]} at sample {i} is outside [-90, 90]")
        if not (np.isfinite(max_gap_s) and max_gap_s > 0):
            raise ConfigError(f"max_gap_s must be a positive number of seconds, got {max_gap_s!r}")
        if not (np.isfinite(min_step_m) and min_step_m >= 0):
            raise ConfigError(f"min_step_m must be >= 0 metres, got {min_step_m!r}")
        distance = (
            _cumulative_distance(t, pos, float(min_step_m)) if distance_m is None else _given(distance_m, t)
        )
        arrays = {"t_s": t, "roll_deg": roll, "pitch_deg": pitch, "yaw_deg": yaw}
        arrays |= {"position_enu": pos, "distance_m": distance}
        for name, a in arrays.items():
            own = a.copy()  # private, read-only copies keep the frozen record frozen
            own.setflags(write=False)
            object.__setattr__(self, name, own)
        object.__setattr__(self, "max_gap_s", float(max_gap_s))
        object.__setattr__(self, "min_step_m", float(min_step_m))
        object.__setattr__(self, "origin", origin)
        rotations = Rotation.from_matrix(attitude_to_matrix(roll, pitch, yaw))
        object.__setattr__(self, "_slerp", Slerp(t, rotations))
        object.__setattr__(self, "_gap_after", dt > self.max_gap_s)

    def __reduce__(self) -> tuple[object, ...]:
        """Pickle as the samples and rebuild (re-validated, read-only) on load, e.g. in a worker."""
        args = (self.t_s, self.roll_deg, self.pitch_deg, self.yaw_deg, self.position_enu)
        return (_rebuild, (args, self.max_gap_s, self.origin, self.min_step_m, self.distance_m))

    def __repr__(self) -> str:
        return (
            f"InsTimeline({len(self.t_s)} samples, t {self.t_start!r}..{self.t_end!r} s, "
            f"{float(self.distance_m[-1]):.3f} m of track, max_gap_s={self.max_gap_s})"
        )

    @classmethod
    def from_geodetic(
        cls,
        t_s: ArrayLike,
        roll_deg: ArrayLike,
        pitch_deg: ArrayLike,
        yaw_deg: ArrayLike,
        lat_deg: ArrayLike,
        lon_deg: ArrayLike,
        alt_m: ArrayLike,
        *,
        origin: LocalTangentPlane | None = None,
        max_gap_s: float = DEFAULT_MAX_GAP_S,
        min_step_m: float = 0.0,
        distance_m: ArrayLike | None = None,
    ) -> InsTimeline:
        """Timeline from geodetic fixes; ENU about ``origin`` (default: the first fix)."""
        t = _as_1d(t_s, "t_s")
        lat, lon, alt = _as_1d(lat_deg, "lat_deg"), _as_1d(lon_deg, "lon_deg"), _as_1d(alt_m, "alt_m")
        for name, a in (("lat_deg", lat), ("lon_deg", lon), ("alt_m", alt)):
            if len(a) != len(t):
                raise InsTimelineError(f"length mismatch: t_s has {len(t)} samples, {name} has {len(a)}")
        if len(t) < MIN_SAMPLES:
            raise InsTimelineError(f"need at least {MIN_SAMPLES} INS samples, got {len(t)}")
        if (np.abs(lat) > 90.0).any():
            i = int(np.argmax(np.abs(lat) > 90.0))
            raise InsTimelineError(f"lat_deg: {lat[i]} at sample {i} is outside [-90, 90]")
        if origin is None:
            origin = LocalTangentPlane(float(lat[0]), float(lon[0]), float(alt[0]))
        return cls(
            t,
            np.asarray(roll_deg),
            np.asarray(pitch_deg),
            np.asarray(yaw_deg),
            origin.to_enu(lat, lon, alt),
            max_gap_s=max_gap_s,
            origin=origin,
            min_step_m=min_step_m,
            distance_m=distance_m,
        )

    # ------------------------------------------------------------------ coverage

    @property
    def t_start(self) -> float:
        return float(self.t_s[0])

    @property
    def t_end(self) -> float:
        return float(self.t_s[-1])

    def __len__(self) -> int:
        return len(self.t_s)

    def _check_times(self, t: ArrayLike) -> FloatArray:
        """Validate query times (any shape) and return them as float64."""
        q = np.asarray(t, dtype=np.float64)
        if not np.isfinite(q).all():
            first = int(np.flatnonzero(~np.isfinite(q.ravel()))[0])
            raise OutOfCoverageError(f"query time at index {first} is NaN or inf")
        if q.size == 0:
            return q
        lo, hi = float(q.min()), float(q.max())
        if lo < self.t_start or hi > self.t_end:
            bad = lo if lo < self.t_start else hi
            raise OutOfCoverageError(
                f"query time {bad!r} is outside the INS coverage [{self.t_start!r}, {self.t_end!r}]"
            )
        if self._gap_after.any():
            flat = q.ravel()
            i = np.clip(np.searchsorted(self.t_s, flat, side="right") - 1, 0, len(self.t_s) - 2)
            inside = self._gap_after[i] & (flat != self.t_s[i]) & (flat != self.t_s[i + 1])
            if inside.any():
                k = int(np.flatnonzero(inside)[0])
                a, b = float(self.t_s[i[k]]), float(self.t_s[i[k] + 1])
                raise InsGapError(
                    f"query time {float(flat[k])!r} falls in an INS gap of {b - a:.3f} s "
                    f"({a!r} .. {b!r}), longer than max_gap_s={self.max_gap_s}"
                )
        return q

    # ------------------------------------------------------------------ point queries

    def rotation_at(self, t: ArrayLike) -> FloatArray:
        """``R_world_body`` by slerp, shape ``t.shape + (3, 3)``. Use :meth:`poses_at` for many points."""
        q = self._check_times(t)
        return self._slerp(q.ravel()).as_matrix().reshape(*q.shape, 3, 3)

    def attitude_at(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(roll, pitch, yaw) degrees at ``t`` (slerped), yaw in [0, 360)."""
        return matrix_to_attitude(self.rotation_at(t))

    def position_at(self, t: ArrayLike) -> FloatArray:
        """ENU position of base_link, linear between samples; shape ``t.shape + (3,)``."""
        q = self._check_times(t)
        flat = q.ravel()
        out = np.stack([np.interp(flat, self.t_s, self.position_enu[:, k]) for k in range(3)], axis=-1)
        return out.reshape(*q.shape, 3)

    def distance_at(self, t: ArrayLike) -> FloatArray:
        """Along-track distance since the first sample at ``t``; same shape as ``t``."""
        q = self._check_times(t)
        return np.interp(q, self.t_s, self.distance_m)

    def time_at_distance(self, s: ArrayLike) -> FloatArray:
        """First time the along-track distance reaches ``s`` (inverse of :meth:`distance_at`)."""
        d = np.asarray(s, dtype=np.float64)
        if not np.isfinite(d).all():
            raise OutOfCoverageError("query distance is NaN or inf")
        total = float(self.distance_m[-1])
        if d.size and (d.min() < 0.0 or d.max() > total):
            bad = float(d.min()) if d.min() < 0.0 else float(d.max())
            raise OutOfCoverageError(f"distance {bad!r} m is outside the INS track coverage [0, {total!r}] m")
        flat = d.ravel()
        i = np.searchsorted(self.distance_m, flat, side="left")  # first sample with distance >= s
        i0 = np.maximum(i - 1, 0)
        d0, d1 = self.distance_m[i0], self.distance_m[i]
        t0, t1 = self.t_s[i0], self.t_s[i]
        span = d1 - d0
        frac = np.divide(flat - d0, span, out=np.zeros_like(flat), where=span > 0)
        out = np.where(i == 0, self.t_s[0], t0 + frac * (t1 - t0))
        self._check_times(out)  # the answer must not sit inside an INS gap
        return out.reshape(d.shape)

    def pose_at(self, t: float) -> Pose:
        """The vehicle pose at one time."""
        q = float(t)
        return Pose(q, self.rotation_at(q), self.position_at(q))

    def poses_at(self, t: ArrayLike, *, step_s: float | None = None) -> tuple[FloatArray, FloatArray]:
        """Poses for many query times (e.g. one per LiDAR point): (R (N, 3, 3), p (N, 3)).

        Slerp runs once per unique query time, or, with ``step_s``, once per node of the grid
        ``min(t) + k * step_s`` (each query takes its nearest node, so the time error is at most
        ``step_s / 2``; use :data:`VLP16_FIRING_SEQUENCE_S` for per-firing deskew). Results are
        indexed back to the queries. Per-point LiDAR times are nearly all distinct, so pass
        ``step_s`` for them: without it the cost is that of one slerp per point.
        """
        q = self._check_times(t).ravel()
        if q.size == 0:
            return np.zeros((0, 3, 3)), np.zeros((0, 3))
        if step_s is None:
            nodes, inverse = np.unique(q, return_inverse=True)
        else:
            if not (np.isfinite(step_s) and step_s > 0):
                raise ConfigError(f"step_s must be a positive number of seconds, got {step_s!r}")
            t0 = float(q.min())
            k = np.rint((q - t0) / step_s).astype(np.int64)
            keys, inverse = np.unique(k, return_inverse=True)
            nodes = np.minimum(t0 + keys * step_s, float(q.max()))
            self._check_times(nodes)
        rotations = self._slerp(nodes).as_matrix()
        positions = np.stack([np.interp(nodes, self.t_s, self.position_enu[:, j]) for j in range(3)], -1)
        return rotations[inverse], positions[inverse]

    # ------------------------------------------------------------------ sensing -> spraying

    def time_after(
        self,
        t0: float,
        d: float,
        *,
        method: str = "track",
        speed_mps: float = STUDY_SPEED_MPS,
    ) -> float:
        """Time at which the vehicle has travelled ``d`` metres further than at ``t0``.

        ``"track"``: along the INS track (distance actually travelled). ``"constant_speed"``: the
        study's ``t0 + d / speed_mps`` (2.44 m at 4.5 km/h gives 1.952 s; the study quotes 1.940 s).
        Either way the result must lie inside the coverage.
        """
        if not (np.isfinite(d) and d >= 0):
            raise ConfigError(f"distance d must be >= 0 metres, got {d!r}")
        self._check_times(t0)
        if method == "track":
            return float(self.time_at_distance(float(self.distance_at(t0)) + d))
        if method == "constant_speed":
            if not (np.isfinite(speed_mps) and speed_mps > 0):
                raise ConfigError(f"speed_mps must be > 0, got {speed_mps!r}")
            t1 = float(t0) + d / speed_mps
            self._check_times(t1)
            return t1
        raise ConfigError(f"unknown time_after method {method!r}; expected one of {TIME_AFTER_METHODS}")

    def attitude_change(self, t0: float, t1: float) -> tuple[float, float, float]:
        """Euler change (d_roll, d_pitch, d_yaw) from ``t0`` to ``t1`` in degrees, wrapped to [-180, 180)."""
        return attitude_difference(self.pose_at(t0), self.pose_at(t1))

    def attitude_changes(
        self,
        t_ref_s: float,
        distances_m: Sequence[float] = STUDY_DISTANCES_M,
        *,
        method: str = "track",
        speed_mps: float = STUDY_SPEED_MPS,
    ) -> tuple[AttitudeChange, ...]:
        """The attitude change at each sensor-to-nozzle distance after sensing at ``t_ref_s``."""
        pose_ref = self.pose_at(t_ref_s)
        out = []
        for d in distances_m:
            t1 = self.time_after(t_ref_s, float(d), method=method, speed_mps=speed_mps)
            pose_spray = self.pose_at(t1)
            d_roll, d_pitch, d_yaw = attitude_difference(pose_ref, pose_spray)
            out.append(
                AttitudeChange(
                    distance_m=float(d),
                    t_ref_s=float(t_ref_s),
                    t_spray_s=t1,
                    attitude_ref=pose_ref.attitude_deg,
                    attitude_spray=pose_spray.attitude_deg,
                    d_roll_deg=d_roll,
                    d_pitch_deg=d_pitch,
                    d_yaw_deg=d_yaw,
                )
            )
        return tuple(out)


def _given(distance_m: ArrayLike, t: FloatArray) -> FloatArray:
    """A given along-track distance per sample: finite, one per sample, never decreasing."""
    d = _as_1d(distance_m, "distance_m")
    if len(d) != len(t):
        raise InsTimelineError(f"length mismatch: t_s has {len(t)} samples, distance_m has {len(d)}")
    if (np.diff(d) < 0).any():
        i = int(np.flatnonzero(np.diff(d) < 0)[0])
        raise InsTimelineError(
            f"distance_m decreases at sample {i + 1}: {float(d[i + 1])!r} after {float(d[i])!r}"
        )
    return d


def _rebuild(
    args: tuple[FloatArray, ...],
    max_gap_s: float,
    origin: LocalTangentPlane | None,
    min_step_m: float,
    distance_m: FloatArray | None = None,
) -> InsTimeline:
    return InsTimeline(
        *args, max_gap_s=max_gap_s, origin=origin, min_step_m=min_step_m, distance_m=distance_m
    )
