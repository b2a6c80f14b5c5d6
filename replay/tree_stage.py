"""The per-tree stage of a replay: a tree's job in, its outcomes out, in whichever process runs it.

This is the contract between the main process and the tree workers (:mod:`replay.tree_worker`):
:class:`TreeJob` (the reference scan's points, and on simulated drives the stretch of truth it is
scored against), :func:`score_tree` / :func:`run_tree` (the pipeline, then the truth scoring) and
:class:`TreeOutcome`. Both the engine and the workers import it; it imports neither.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from canopycorr.errors import CanopycorrError
from canopycorr.pipeline import PipelineConfig, TreeFrame, TreeResult, process_tree
from canopycorr.timeline import InsTimeline
from replay.truth import (
    TruthCoverageError,
    TruthPoses,
    score,
    true_nozzle_points_at,
    true_outline,
    true_world_points,
)
from replay.truth_stream import TruthTrack
from replay.truth_window import TruthWindow

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TreeSummary:
    """The scalar figures of a :class:`TreeResult` (what the results table holds), nothing heavy."""

    tree_id: int
    t_ref_s: float
    t_spray_s: float
    distance_m: float
    model: str
    attitude_ref: tuple[float, float, float]
    attitude_spray: tuple[float, float, float]
    position_world: tuple[float, float, float]
    d_roll_deg: float
    d_pitch_deg: float
    d_yaw_deg: float
    mean_abs_change_m: tuple[float, float, float]
    n_points_frame: int
    n_points_canopy: int
    area_scanned_m2: float
    area_corrected_m2: float
    area_intersection_m2: float
    offtarget_pct: float

    @classmethod
    def of(cls, r: TreeResult) -> TreeSummary:
        return cls(**{f: getattr(r, f) for f in cls.__dataclass_fields__})


@dataclass(frozen=True, eq=False)
class TreeOutcome:
    """One pipeline result plus, on simulated drives, its score against the truth.

    ``result`` is the full :class:`TreeResult` (points, maps, polygons) while the tree is logged;
    the replay then keeps only its :class:`TreeSummary` unless asked to keep the points. Errors
    are mean point distances (m), off-target shares against the true outline in % (see
    :class:`replay.truth.TruthScore`); ``row_m`` is the tree's place along the track from the
    drive's start; ``true_points`` the true canopy in the nozzle frame and ``true_outline`` its
    x-z outline (both dropped with the points).
    """

    result: TreeResult | TreeSummary
    error_uncorrected_m: float | None
    error_corrected_m: float | None
    offtarget_uncorrected_pct: float | None = None
    offtarget_residual_pct: float | None = None
    row_m: float = math.nan
    true_points: FloatArray | None = None
    true_outline: FloatArray | None = None


@dataclass(frozen=True, eq=False)
class TreeJob:
    """A tree ready for the pipeline: the frame, the raw (not deskewed) body points and times,
    and on simulated drives the stretch of the truth track it is scored against."""

    frame: TreeFrame
    raw_body: FloatArray
    times_s: FloatArray
    row_position_m: float
    truth: TruthTrack | None = None

    def t_first_s(self) -> float:
        """The earliest time the tree needs: its first point's, or its reference time."""
        t_ref = self.frame.t_ref_s
        return min(float(self.times_s.min()), t_ref) if self.times_s.size else t_ref


def run_tree(
    job: TreeJob, timeline: InsTimeline, truth: TruthPoses | None, config: PipelineConfig
) -> list[TreeOutcome] | str:
    """Pipeline + truth scoring for one tree; a one-line reason instead when it cannot be done.

    Distances whose spraying time lies past the end of the INS track are left out (near the end
    of a drive); the tree is skipped only when none is left.
    """
    reachable = _reachable(job.frame, timeline, config)
    if isinstance(reachable, str):
        return reachable
    config = reachable
    try:
        results = process_tree(job.frame, timeline, config)
    except CanopycorrError as exc:
        return f"tree {job.frame.tree_id}: {exc}"
    row_m = job.row_position_m
    if truth is None or not results:
        return [TreeOutcome(r, None, None, row_m=row_m) for r in results]
    index = _canopy_rows(job.frame, results[0], config)
    raw, times = job.raw_body[index], job.times_s[index]
    try:
        world = true_world_points(truth, raw, times)
    except TruthCoverageError:
        return [TreeOutcome(r, None, None, row_m=row_m) for r in results]
    # One truth prediction per distance, shared by every model at that distance.
    distances = sorted({r.distance_m for r in results})
    nozzles = [config.nozzle(config.distances_m.index(d)) for d in distances]
    true_at = dict(
        zip(
            distances, true_nozzle_points_at(truth, world, job.frame.t_ref_s, distances, nozzles), strict=True
        )
    )
    # The true outline per distance, drawn as the pipeline draws its own (shared by every model).
    outlines = {
        d: None if p is None else true_outline(p, config.shrink, config.boundary_thin_m)
        for d, p in true_at.items()
    }
    out: list[TreeOutcome] = []
    for r in results:
        true, outline = true_at[r.distance_m], outlines[r.distance_m]
        if true is None or outline is None:
            out.append(TreeOutcome(r, None, None, row_m=row_m))
            continue
        s = score(r.scanned_points, r.corrected_points, r.polygon_scanned, r.polygon_corrected, true, outline)
        out.append(
            TreeOutcome(
                r,
                s.error_uncorrected_m,
                s.error_corrected_m,
                s.offtarget_uncorrected_pct,
                s.offtarget_residual_pct,
                row_m,
                true,
                outline,
            )
        )
    return out


def _stretch(job: TreeJob, config: PipelineConfig) -> tuple[float, float, float]:
    """The job's stretch of truth as a window is asked for it: from its first point's time,
    until the track is the farthest nozzle's distance past its reference time."""
    return job.t_first_s(), job.frame.t_ref_s, max(config.distances_m)


def truth_ready(job: TreeJob, truth: TruthWindow | None, config: PipelineConfig) -> bool:
    """Whether :func:`with_truth` can cut the job's stretch now (a window fed as the drive is
    read may not have it yet; without a window or a feed, always)."""
    return truth is None or truth.ready_for(*_stretch(job, config))


def with_truth(job: TreeJob, truth: TruthWindow | None, config: PipelineConfig) -> TreeJob:
    """The job carrying its stretch of the truth track (unchanged without a truth window)."""
    if truth is None:
        return job
    return replace(job, truth=truth.span(*_stretch(job, config)))


def score_tree(job: TreeJob, timeline: InsTimeline, config: PipelineConfig) -> list[TreeOutcome] | str:
    """:func:`run_tree` against the stretch of truth the job carries (none: not scored)."""
    span = job.truth
    poses = None if span is None else TruthPoses(span.t_s, span.rotation, span.translation)
    return run_tree(job, timeline, poses, config)


def _canopy_rows(frame: TreeFrame, result: TreeResult, config: PipelineConfig) -> NDArray[np.intp]:
    """Rows of the frame that became the canopy points: the ROI crop minus the ground inliers.

    Checked against the points themselves; a nearest-neighbour match is the fallback should the
    pipeline ever reorder or alter them.
    """
    rows = np.flatnonzero(config.roi.mask(frame.points_body))
    if rows.size == result.ground.inliers.size:
        rows = rows[~result.ground.inliers]
        if rows.size == result.scanned_points.shape[0] and np.array_equal(
            frame.points_body[rows], result.scanned_points
        ):
            return rows
    return np.asarray(cKDTree(frame.points_body).query(result.scanned_points, k=1)[1], dtype=np.intp)


def light(o: TreeOutcome) -> TreeOutcome:
    """The outcome with only its figures: memory per tree stays a few hundred bytes."""
    r = o.result if isinstance(o.result, TreeSummary) else TreeSummary.of(o.result)
    return replace(o, result=r, true_points=None, true_outline=None)


def _reachable(frame: TreeFrame, timeline: InsTimeline, config: PipelineConfig) -> PipelineConfig | str:
    try:
        s_ref = float(timeline.distance_at(frame.t_ref_s))
    except CanopycorrError as exc:
        return f"tree {frame.tree_id}: {exc}"
    end = float(timeline.distance_m[-1])
    keep = [k for k, d in enumerate(config.distances_m) if s_ref + d <= end]
    if len(keep) == len(config.distances_m):
        return config
    if not keep:
        return f"tree {frame.tree_id}: the INS track ends {end - s_ref:.2f} m after it, before every nozzle"
    return replace(
        config,
        distances_m=tuple(config.distances_m[k] for k in keep),
        nozzles=tuple(config.nozzle(k) for k in keep),
    )


__all__ = [
    "TreeJob",
    "TreeOutcome",
    "TreeSummary",
    "light",
    "run_tree",
    "score_tree",
    "truth_ready",
    "with_truth",
]
