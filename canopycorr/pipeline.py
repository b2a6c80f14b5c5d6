"""One tree frame in, one :class:`TreeResult` per (model, sensor-to-nozzle distance) out.

Steps (method.md): optional per-point deskew into the body frame at the reference time, ROI
crop, MSAC ground removal, then for each model and distance: the spraying time (track distance or
constant speed), the two poses, the model's prediction of the canopy in the nozzle frame, the mean
absolute change per axis, density maps before/after on one grid shared by every result of the
tree, the two boundaries and the off-target area.

A density map's observed cells are those inside its own cloud's boundary (the scanned outline
before, the corrected outline after; see :mod:`canopycorr.density`). Boundaries are computed on
every canopy point, as MATLAB's ``boundary()`` is; ``boundary_thin_m`` thins the points to cells of
that size first, about 3x faster but not the same outline (:mod:`canopycorr.boundary`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from canopycorr.boundary import DEFAULT_SHRINK, boundary_polygon, offtarget
from canopycorr.checks import as_coords, as_vector, positive, readonly
from canopycorr.correction import MODEL_NAMES, Pose, attitude_difference, correct
from canopycorr.density import CELL_SIZE_M, DensityMap, density_map, shared_grid
from canopycorr.errors import ConfigError, EmptyCloudError, InvalidPointsError
from canopycorr.frames import Transform, nozzle_lever_arm
from canopycorr.ground import (
    GROUND_CONFIDENCE,
    GROUND_MAX_ANGLE_DEG,
    GROUND_MAX_DISTANCE_M,
    GROUND_MAX_ITERATIONS,
    PlaneFit,
    Roi,
    remove_ground,
)
from canopycorr.timeline import STUDY_DISTANCES_M, STUDY_SPEED_MPS, TIME_AFTER_METHODS

FloatArray = NDArray[np.float64]

#: The opt-in thinning cell for faster boundaries (m). Off by default: on leaf-cluster canopies it
#: moves the critical alpha and with it the outline (:mod:`canopycorr.boundary`, "Thinning").
FAST_BOUNDARY_THIN_M = 0.04


class Timeline(Protocol):
    """What the pipeline needs of :class:`canopycorr.timeline.InsTimeline`."""

    def pose_at(self, t: float) -> Pose: ...

    def poses_at(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]: ...

    def time_after(self, t0: float, d: float, *, method: str = ..., speed_mps: float = ...) -> float: ...


@dataclass(frozen=True)
class PipelineConfig:
    """Parameters of :func:`process_tree`; checked on construction (:class:`ConfigError`).

    ``nozzles`` holds one ``base_link_T_nozzle`` per distance (default
    :func:`canopycorr.frames.nozzle_lever_arm`). ``deskew`` moves each point into the body frame
    at the reference time using its own time (when the frame has point times).
    """

    roi: Roi
    distances_m: tuple[float, ...] = STUDY_DISTANCES_M
    models: tuple[str, ...] = ("paper",)
    ground_max_distance_m: float = GROUND_MAX_DISTANCE_M
    ground_reference_normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    ground_max_angle_deg: float = GROUND_MAX_ANGLE_DEG
    ground_iterations: int = GROUND_MAX_ITERATIONS
    ground_confidence: float = GROUND_CONFIDENCE
    seed: int = 0
    cell_size: tuple[float, float] = CELL_SIZE_M
    shrink: float = DEFAULT_SHRINK
    boundary_thin_m: float | None = None
    distance_method: str = "track"
    speed_mps: float = STUDY_SPEED_MPS
    nozzles: tuple[Transform, ...] | None = None
    deskew: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.roi, Roi):
            raise ConfigError(f"roi must be a Roi, got {type(self.roi).__name__}")
        distances = tuple(float(d) for d in self.distances_m)
        if not distances:
            raise ConfigError("distances_m must name at least one distance")
        for d in distances:
            positive(d, "distances_m entry")
        object.__setattr__(self, "distances_m", distances)
        models = tuple(self.models)
        unknown = [m for m in models if m not in MODEL_NAMES]
        if not models or unknown:
            raise ConfigError(f"models must be a non-empty subset of {MODEL_NAMES}, got {self.models!r}")
        object.__setattr__(self, "models", models)
        if self.distance_method not in TIME_AFTER_METHODS:
            raise ConfigError(
                f"distance_method must be one of {TIME_AFTER_METHODS}, got {self.distance_method!r}"
            )
        positive(self.speed_mps, "speed_mps")
        positive(self.ground_max_distance_m, "ground_max_distance_m")
        if not 0.0 <= float(self.shrink) <= 1.0:
            raise ConfigError(f"shrink must be in [0, 1], got {self.shrink!r}")
        if self.boundary_thin_m is not None:
            positive(self.boundary_thin_m, "boundary_thin_m")
        positive(self.cell_size[0], "cell_size[0]")
        positive(self.cell_size[1], "cell_size[1]")
        if self.nozzles is not None and len(self.nozzles) != len(distances):
            raise ConfigError(
                f"nozzles must hold one transform per distance ({len(distances)}), got {len(self.nozzles)}"
            )

    def nozzle(self, k: int) -> Transform:
        """``base_link_T_nozzle`` for the k-th distance."""
        return self.nozzles[k] if self.nozzles is not None else nozzle_lever_arm(self.distances_m[k])


@dataclass(frozen=True, eq=False)
class TreeFrame:
    """The scan chosen for one tree: points in base_link (N, 3), optional per-point times (N,)."""

    tree_id: int
    t_ref_s: float
    points_body: FloatArray
    point_times_s: FloatArray | None = None

    def __post_init__(self) -> None:
        what = f"tree {self.tree_id}"
        if not np.isfinite(self.t_ref_s):
            raise InvalidPointsError(f"{what}: t_ref_s must be finite, got {self.t_ref_s!r}")
        object.__setattr__(self, "t_ref_s", float(self.t_ref_s))
        pts = as_coords(self.points_body, f"{what}: points_body", 3)
        object.__setattr__(self, "points_body", readonly(pts.copy()))
        if self.point_times_s is not None:
            times = as_vector(self.point_times_s, f"{what}: point_times_s")
            if times.shape[0] != pts.shape[0]:
                raise InvalidPointsError(
                    f"{what}: point_times_s has {times.shape[0]} entries for {pts.shape[0]} points"
                )
            object.__setattr__(self, "point_times_s", readonly(times.copy()))


@dataclass(frozen=True, eq=False)
class TreeResult:
    """The outcome for one tree, one correction model and one sensor-to-nozzle distance.

    Attitudes are (roll, pitch, yaw) in degrees; changes are spray minus reference, yaw wrapped.
    ``scanned_points`` are the canopy points (base_link, sensing time); ``corrected_points`` the
    model's prediction of them in the nozzle frame at spraying time. Polygons are (K, 2) x-z
    vertex rings; both density maps lie on the same grid. ``position_world`` is the canopy
    points' centroid in the world (ENU metres), placed with the pose at the reference time: where
    the tree stands.
    """

    tree_id: int
    t_ref_s: float
    t_spray_s: float
    distance_m: float
    model: str
    attitude_ref: tuple[float, float, float]
    attitude_spray: tuple[float, float, float]
    d_roll_deg: float
    d_pitch_deg: float
    d_yaw_deg: float
    mean_abs_change_m: tuple[float, float, float]
    n_points_frame: int
    n_points_canopy: int
    scanned_points: FloatArray
    corrected_points: FloatArray
    density_before: DensityMap
    density_after: DensityMap
    polygon_scanned: FloatArray
    polygon_corrected: FloatArray
    area_scanned_m2: float
    area_corrected_m2: float
    area_intersection_m2: float
    offtarget_pct: float
    ground: PlaneFit = field(repr=False)
    position_world: tuple[float, float, float] = (math.nan, math.nan, math.nan)


def deskew(
    points_body: FloatArray, point_times_s: FloatArray, t_ref_s: float, timeline: Timeline
) -> FloatArray:
    """Move points measured at their own times into the body frame at ``t_ref_s``.

    ``p_ref = R_ref^T (R_i p_i + t_i - t_ref)`` with each point's pose from ``timeline.poses_at``.
    """
    rot, pos = timeline.poses_at(point_times_s)
    ref = timeline.pose_at(t_ref_s)
    world = np.einsum("nij,nj->ni", rot, points_body) + pos
    return (world - ref.translation) @ ref.rotation


def _xz(points: FloatArray) -> FloatArray:
    return points[:, [0, 2]]


def process_tree(frame: TreeFrame, timeline: Timeline, config: PipelineConfig) -> list[TreeResult]:
    """Run the method on one tree frame; one result per (model, distance), models outermost."""
    what = f"tree {frame.tree_id}"
    points = frame.points_body
    if points.shape[0] == 0:
        raise EmptyCloudError(f"{what}: the frame holds no points")
    if config.deskew and frame.point_times_s is not None:
        points = deskew(points, frame.point_times_s, frame.t_ref_s, timeline)
    cropped = points[config.roi.mask(points)]
    if cropped.shape[0] < 3:
        raise EmptyCloudError(
            f"{what}: {cropped.shape[0]} of {points.shape[0]} points inside the ROI {config.roi}; need >= 3"
        )
    canopy, ground = remove_ground(
        cropped,
        max_distance=config.ground_max_distance_m,
        reference_normal=config.ground_reference_normal,
        max_angle_deg=config.ground_max_angle_deg,
        iterations=config.ground_iterations,
        confidence=config.ground_confidence,
        seed=config.seed,
    )
    if canopy.shape[0] < 3:
        raise EmptyCloudError(
            f"{what}: {canopy.shape[0]} canopy points left after removing {ground.n_inliers} ground points"
        )

    readonly(canopy)
    pose_ref = timeline.pose_at(frame.t_ref_s)
    attitude_ref = pose_ref.attitude_deg
    centroid = pose_ref.world_T_body.apply(canopy.mean(axis=0, keepdims=True))[0]
    position_world = (float(centroid[0]), float(centroid[1]), float(centroid[2]))
    runs: list[tuple[str, int, float, Pose, FloatArray]] = []
    spray_poses: dict[int, tuple[float, Pose]] = {}
    for k, d in enumerate(config.distances_m):
        t_spray = timeline.time_after(
            frame.t_ref_s, d, method=config.distance_method, speed_mps=config.speed_mps
        )
        spray_poses[k] = (t_spray, timeline.pose_at(t_spray))
    for model in config.models:
        for k in range(len(config.distances_m)):
            t_spray, pose_spray = spray_poses[k]
            predicted = correct(model, canopy, pose_ref, pose_spray, config.nozzle(k))
            runs.append((model, k, t_spray, pose_spray, readonly(predicted)))

    grid = shared_grid(canopy, *(r[4] for r in runs), cell_size=config.cell_size)
    thin = config.boundary_thin_m
    poly_scanned = readonly(boundary_polygon(_xz(canopy), config.shrink, thin_cell_m=thin))
    before = density_map(canopy, grid, observed_region=poly_scanned)
    results: list[TreeResult] = []
    for model, k, t_spray, pose_spray, predicted in runs:
        poly_corrected = readonly(boundary_polygon(_xz(predicted), config.shrink, thin_cell_m=thin))
        area = offtarget(poly_scanned, poly_corrected)
        change = np.abs(predicted - canopy).mean(axis=0)
        d_roll, d_pitch, d_yaw = attitude_difference(pose_ref, pose_spray)
        results.append(
            TreeResult(
                tree_id=frame.tree_id,
                t_ref_s=frame.t_ref_s,
                t_spray_s=float(t_spray),
                distance_m=config.distances_m[k],
                model=model,
                attitude_ref=attitude_ref,
                attitude_spray=pose_spray.attitude_deg,
                d_roll_deg=d_roll,
                d_pitch_deg=d_pitch,
                d_yaw_deg=d_yaw,
                mean_abs_change_m=(float(change[0]), float(change[1]), float(change[2])),
                n_points_frame=int(frame.points_body.shape[0]),
                n_points_canopy=int(canopy.shape[0]),
                scanned_points=canopy,
                corrected_points=predicted,
                density_before=before,
                density_after=density_map(predicted, grid, observed_region=poly_corrected),
                polygon_scanned=poly_scanned,
                polygon_corrected=poly_corrected,
                area_scanned_m2=area.area_scanned_m2,
                area_corrected_m2=area.area_corrected_m2,
                area_intersection_m2=area.area_intersection_m2,
                offtarget_pct=area.offtarget_pct,
                ground=ground,
                position_world=position_world,
            )
        )
    return results


def process_trees(
    frames: Sequence[TreeFrame], timeline: Timeline, config: PipelineConfig
) -> list[TreeResult]:
    """:func:`process_tree` over several frames, results concatenated in order."""
    out: list[TreeResult] = []
    for frame in frames:
        out.extend(process_tree(frame, timeline, config))
    return out
