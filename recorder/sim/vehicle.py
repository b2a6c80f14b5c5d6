"""The vehicle: a rigid body on four wheels whose attitude follows the ground, and its drive.

The body axes come from the wheel contacts (x from the rear axle's middle to the front axle's, y
from the right wheels to the left, z normal to both); base_link sits so that the LiDAR is
``lidar_height_m`` above the contacts' centre along body z. The drive integrates a speed profile
(mean plus slow sinusoids) along the 3D path of base_link, on a 1 ms grid.

:func:`tune_pattern` adjusts a terrain pattern's knot values until the attitude of the vehicle at
the reference tree, and after it has travelled each target distance further along its track,
equals the targets (the study's table for the presets).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from canopycorr.frames import matrix_to_attitude, wrap_deg
from recorder.sim.config import SimConfig, SimConfigError
from recorder.sim.terrain import GRID_STEP_M, SITE_TARGETS, Pattern, Terrain

FloatArray = NDArray[np.float64]
TIME_STEP_S = 0.001
PRE_ROLL_S = 2.0
POST_ROLL_S = 15.0
START_S = -3.0  # axle centre at t = 0, metres before the first tree


def row_to_world(bearing_deg: float) -> FloatArray:
    """Rotation taking row-frame (s, l, z) vectors to ENU for a row along compass ``bearing_deg``."""
    b = np.deg2rad(bearing_deg)
    return np.array([[np.sin(b), -np.cos(b), 0.0], [np.cos(b), np.sin(b), 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class VehicleGeometry:
    wheelbase_m: float
    track_m: float
    lidar_height_m: float
    mount_translation: tuple[float, float, float]


def body_pose_row(terrain: Terrain, geom: VehicleGeometry, sc: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(R_row_body (N,3,3), base_link position (N,3)) with the axle centre at along-row ``sc``."""
    sc = np.asarray(sc, dtype=np.float64)
    lat, rate = terrain.path_at(sc)
    phi = np.arctan(rate)
    cf, sf = np.cos(phi), np.sin(phi)
    hl, ht = 0.5 * geom.wheelbase_m, 0.5 * geom.track_m
    fs, fl = sc + hl * cf, lat + hl * sf
    rs, rl = sc - hl * cf, lat - hl * sf
    ds, dl = -sf * ht, cf * ht  # towards the left wheels
    z_fl = terrain.height_at(fs + ds, fl + dl)
    z_fr = terrain.height_at(fs - ds, fl - dl)
    z_rl = terrain.height_at(rs + ds, rl + dl)
    z_rr = terrain.height_at(rs - ds, rl - dl)
    x = np.stack([fs - rs, fl - rl, 0.5 * (z_fl + z_fr - z_rl - z_rr)], -1)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y_raw = np.stack([2 * ds + 0 * sc, 2 * dl + 0 * sc, 0.5 * (z_fl + z_rl - z_fr - z_rr)], -1)
    z = np.cross(x, y_raw)
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    y = np.cross(z, x)
    rot = np.stack([x, y, z], -1)
    centre = np.stack([sc, lat, 0.25 * (z_fl + z_fr + z_rl + z_rr)], -1)
    offset = np.array([0.0, 0.0, geom.lidar_height_m]) - np.asarray(geom.mount_translation)
    return rot, centre + rot @ offset


def site_targets(config: SimConfig) -> NDArray[np.float64]:
    """(K, 4) rows (distance, roll, pitch, yaw) the terrain is tuned to."""
    rows = config.terrain_targets if config.terrain_targets is not None else SITE_TARGETS[config.site]
    t = np.array(rows, dtype=np.float64)
    if config.terrain_targets is None and config.site == "flat":
        t[:, 3] = config.heading_deg
    elif config.terrain_targets is None:
        t[:, 3] += config.heading_deg - 136.0
    if t.ndim != 2 or t.shape[1] != 4 or t.shape[0] < 2 or t[0, 0] != 0.0 or np.any(np.diff(t[:, 0]) <= 0):
        raise SimConfigError(
            "SimConfig: terrain_targets must be >= 2 rows (distance, roll, pitch, yaw), distances "
            f"increasing from 0; got {rows!r}"
        )
    return t


@dataclass(frozen=True)
class TuneResult:
    pattern: Pattern
    terrain: Terrain
    bearing_deg: float
    residual_deg: float  # worst |target - achieved| over all knots and angles


def _wander(config: SimConfig, s: FloatArray) -> FloatArray:
    rng = np.random.default_rng([config.seed, 11])
    ph = rng.uniform(0, 2 * np.pi, 2)
    a = config.steering_wander_m
    return a * np.sin(2 * np.pi * s / 27.0 + ph[0]) + 0.5 * a * np.sin(2 * np.pi * s / 11.0 + ph[1])


def tune_pattern(config: SimConfig, s_lo: float, s_hi: float, geom: VehicleGeometry) -> TuneResult:
    """Fixed-point iteration on the knot values and positions; converges in a few steps."""
    targets = site_targets(config)
    s_ref = config.reference_tree * config.spacing_m
    n = round((s_hi - s_lo) / GRID_STEP_M) + 1
    wander = _wander(config, s_lo + GRID_STEP_M * np.arange(n, dtype=np.float64))
    d = targets[:, 0]
    grade, cross, heading = targets[:, 2].copy(), targets[:, 1].copy(), targets[:, 3] - config.heading_deg
    anchor, knots = s_ref, d.copy()
    sc = np.arange(s_ref - 5.0, s_ref + d[-1] + 5.0, 0.005)
    residual = np.inf
    for _ in range(12):
        pattern = Pattern(anchor, tuple(knots), tuple(grade), tuple(cross), tuple(heading))
        terrain = Terrain.build(pattern, s_lo, s_hi, wander)
        bearing = config.heading_deg + pattern.mean_heading_deg()
        _, pos = body_pose_row(terrain, geom, sc)
        sc0 = float(np.interp(s_ref, pos[:, 0], sc))
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
        sc_k = np.interp(np.interp(sc0, sc, arc) + d, arc, sc)
        r_k, _ = body_pose_row(terrain, geom, sc_k)
        roll, pitch, yaw = matrix_to_attitude(row_to_world(bearing) @ r_k)
        res = np.stack([targets[:, 1] - roll, targets[:, 2] - pitch, wrap_deg(targets[:, 3] - yaw)])
        residual = float(np.abs(res).max())
        if residual < 1e-3:
            break
        cross, grade, heading = cross + res[0], grade + res[1], heading + res[2]
        anchor, knots = sc0, np.concatenate([[0.0], (sc_k - sc0)[1:]])
    return TuneResult(pattern, terrain, bearing, residual)


class Drive:
    """The vehicle's motion: axle-centre along-row position on a 1 ms time grid (t relative to start)."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        mt = config.mount_translation
        self.geometry = VehicleGeometry(
            config.wheelbase_m, config.track_m, config.lidar_height_m, (mt[0], mt[1], mt[2])
        )
        v0 = config.speed_kmh / 3.6
        dv = config.speed_variation_kmh / 3.6
        span = (v0 + dv) * (config.duration_s + POST_ROLL_S) * 1.1
        self.s_lo = START_S - v0 * PRE_ROLL_S - 25.0
        self.s_hi = START_S + span + 25.0
        tuned = tune_pattern(config, self.s_lo, self.s_hi, self.geometry)
        self.tuning = tuned
        self.terrain = tuned.terrain
        self.bearing_deg = tuned.bearing_deg
        self.q_world_row = row_to_world(tuned.bearing_deg)

        rng = np.random.default_rng([config.seed, 12])
        periods, phases = np.array([7.3, 17.9]), rng.uniform(0, 2 * np.pi, 2)
        self.t_grid = np.arange(-PRE_ROLL_S, config.duration_s + POST_ROLL_S + TIME_STEP_S, TIME_STEP_S)
        shape = np.sin(2 * np.pi * self.t_grid[:, None] / periods + phases) @ np.array([0.7, 0.3])
        speed = v0 + dv * shape
        dist = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * TIME_STEP_S)])
        dist -= np.interp(0.0, self.t_grid, dist)
        sc = np.arange(START_S - v0 * PRE_ROLL_S - 2.0, START_S + span, 0.01)
        _, pos = body_pose_row(self.terrain, self.geometry, sc)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
        arc -= np.interp(START_S, sc, arc)
        self.sc_grid = np.interp(dist, arc, sc)
        self.speed_grid = speed

    def sc_at(self, t_rel: FloatArray) -> FloatArray:
        """Axle-centre along-row position at times relative to the drive's start."""
        t = np.asarray(t_rel, dtype=np.float64)
        if np.any(t < self.t_grid[0]) or np.any(t > self.t_grid[-1]):
            raise ValueError(
                f"time {float(t.min()):.3f}..{float(t.max()):.3f} s outside the simulated "
                f"{self.t_grid[0]:.1f}..{self.t_grid[-1]:.1f} s"
            )
        x = (t - self.t_grid[0]) / TIME_STEP_S
        i = np.clip(x.astype(np.int64), 0, len(self.t_grid) - 2)
        w = x - i
        return self.sc_grid[i] * (1.0 - w) + self.sc_grid[i + 1] * w

    def poses_row(self, t_rel: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(R_row_body, base_link position) in the row frame at ``t_rel``."""
        return body_pose_row(self.terrain, self.geometry, self.sc_at(t_rel))

    def poses_world(self, t_rel: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(R_world_body, base_link position ENU) at ``t_rel``."""
        rot, pos = self.poses_row(t_rel)
        return self.q_world_row @ rot, pos @ self.q_world_row.T
