"""Per-tree processing over a whole drive, in one streaming pass.

Each decoded rotation goes to the logger (raw points) and is cut down to the target-row band.
The band points in base_link and their along-row coordinates (track distance at their time plus
their x) feed an incremental tree finder: once the vehicle is a few tree spacings past a tree,
the tree is final, its reference scan (the buffered scan centred nearest on it) becomes a
``TreeFrame``, :func:`canopycorr.pipeline.process_tree` runs on it and, on simulated drives, every
prediction is scored against the truth. Only a few metres of band points are buffered, so memory
does not grow with the drive's length. With ``workers > 0`` the per-tree work runs in that many
worker processes (:mod:`replay.tree_worker`), overlapping the reading and decoding here, and here
whenever their queue is full; the truth track is read lazily where the trees are
(:mod:`replay.truth_window`).
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from canopycorr.correction import DEFAULT_MODEL, MODEL_NAMES
from canopycorr.errors import CanopycorrError
from canopycorr.frames import Transform
from canopycorr.ground import Roi
from canopycorr.pipeline import STUDY_DISTANCES_M, PipelineConfig, TreeFrame, TreeResult, process_tree
from canopycorr.timeline import DEFAULT_MAX_GAP_S, VLP16_FIRING_SEQUENCE_S, InsTimeline
from canopycorr.trees import find_trees
from recorder.devicetime import LidarTimeBase
from recorder.stopping import STOP
from replay.memory import release_free_memory
from replay.reader import (
    DriveInfo,
    ReplayInputError,
    Scan,
    TimeRange,
    TruthTrack,
    build_timeline,
    is_decoder_model,
    iter_scans,
    read_drive_info,
    window_ns,
)
from replay.timebase import drive_times
from replay.truth import (
    TruthCoverageError,
    TruthPoses,
    score,
    true_nozzle_points_at,
    true_outline,
    true_world_points,
)
from replay.truth_window import TruthWindow, has_truth

FloatArray = NDArray[np.float64]
DEFAULT_SPACING_M = 1.22
#: Freed heap memory goes back to the system every this many rotations (about 13 s of drive):
#: without it resident memory creeps up with the drive's length (replay.memory).
RELEASE_EVERY_SCANS = 64
_NS = 1_000_000_000
#: Plausible sensor-to-nozzle distances: a sprayer's nozzles sit a few metres behind the sensor
#: (the study: 2.44-7.32 m); beyond 20 m the INS track between sensing and spraying is the
#: correction, not the canopy (and 244 is 2.44 typed without its point).
MAX_DISTANCE_M = 20.0
MAX_BOUNDARY_THIN_M = 0.5
MAX_WORKERS = 64


@dataclass(frozen=True)
class ReplayConfig:
    """What to replay and how. Bands are in base_link metres (target row on the right, y < 0)."""

    models: tuple[str, ...] = (DEFAULT_MODEL,)
    distances_m: tuple[float, ...] = STUDY_DISTANCES_M
    window: TimeRange = field(default_factory=TimeRange)
    recover: bool = False
    lidar_model: str | None = None
    deskew: bool = False
    nominal_spacing_m: float | None = None
    row_band_y: tuple[float, float] = (-3.75, -1.75)
    band_z: tuple[float, float] = (-2.5, 2.5)
    canopy_min_z: float = -1.0
    distance_method: str = "track"
    seed: int = 0
    boundary_thin_m: float | None = None
    workers: int = 1
    decode_in_worker: bool = False
    keep_points: bool = False
    lookahead_spacings: float = 3.0
    ins_max_gap_s: float = DEFAULT_MAX_GAP_S  # longest INS gap a query may fall in (--ins-max-gap)

    def __post_init__(self) -> None:
        bad = [m for m in self.models if m not in MODEL_NAMES]
        if not self.models or bad:
            raise ReplayInputError(f"--model must be among {', '.join(MODEL_NAMES)} or 'all', got {bad}")
        if not self.distances_m or any(not (0 < d <= MAX_DISTANCE_M) for d in self.distances_m):
            raise ReplayInputError(
                f"--distances must be sensor-to-nozzle metres in (0, {MAX_DISTANCE_M:g}], got "
                + ",".join(f"{d:g}" for d in self.distances_m)
            )
        if len(set(self.distances_m)) != len(self.distances_m):
            raise ReplayInputError(f"--distances names a distance twice: {self.distances_m}")
        if not 0 <= self.workers <= MAX_WORKERS:
            raise ReplayInputError(f"--workers must be in 0..{MAX_WORKERS}, got {self.workers}")
        if not (self.ins_max_gap_s > 0 and math.isfinite(self.ins_max_gap_s)):
            raise ReplayInputError(f"--ins-max-gap must be positive seconds, got {self.ins_max_gap_s}")
        thin = self.boundary_thin_m
        if thin is not None and not (0 < thin <= MAX_BOUNDARY_THIN_M):
            raise ReplayInputError(
                f"--boundary-thin must be a cell size in metres in (0, {MAX_BOUNDARY_THIN_M:g}], got {thin}"
            )
        for name, value in (("--start", self.window.start_s), ("--end", self.window.end_s)):
            if value is not None and not math.isfinite(value):
                raise ReplayInputError(f"{name} must be a finite number of seconds, got {value}")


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


@dataclass(frozen=True)
class ReplayStats:
    scans: int
    points: int
    trees_found: int
    trees_processed: int
    skipped: tuple[str, ...]
    ins_source: str
    simulated: bool
    worker_peak_mb: float = 0.0
    worker_cpu_s: float = 0.0
    worker_rss_mb: tuple[float, ...] = ()  # the busiest worker's resident memory every few trees
    trees_in_main: int = 0  # trees run by the main process itself (the pool's queue was full)
    time_notes: tuple[str, ...] = ()  # missing INS, unlocked clocks, INS not covering the LiDAR
    damaged: tuple[str, ...] = ()  # damaged chunks/records skipped in recover mode (offset, span lost)


@dataclass(frozen=True, eq=False)
class ReplayOutput:
    outcomes: list[TreeOutcome]
    stats: ReplayStats
    info: DriveInfo
    timeline: InsTimeline | None


class ReplaySink(Protocol):
    """Where the replay's stages go (the Rerun logger, or nothing for headless checks)."""

    def begin(self, info: DriveInfo, timeline: InsTimeline | None, config: ReplayConfig) -> None: ...

    def scan(self, scan: Scan, distance_m: float) -> None: ...

    def tree(self, row_position_m: float, outcomes: list[TreeOutcome], timeline: InsTimeline) -> None: ...

    def end(self, outcomes: list[TreeOutcome]) -> None: ...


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


def with_truth(job: TreeJob, truth: TruthWindow | None, config: PipelineConfig) -> TreeJob:
    """The job carrying its stretch of the truth track (unchanged without a truth window)."""
    if truth is None:
        return job
    span = truth.span(job.t_first_s(), job.frame.t_ref_s, max(config.distances_m))
    return replace(job, truth=span)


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


def _light(o: TreeOutcome) -> TreeOutcome:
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


# ------------------------------------------------------------------------------------ tree finder
@dataclass(frozen=True, eq=False)
class _BandScan:
    index: int
    t_ref_s: float
    center_m: float
    points: FloatArray  # base_link at t_ref (deskewed) or as measured
    raw: FloatArray  # base_link as measured
    times_s: FloatArray
    along_m: FloatArray  # along-row coordinate of every band point


class TreeTracker:
    """Incremental tree finding along the row with a bounded buffer of recent band scans."""

    def __init__(self, spacing_m: float, lookahead_spacings: float = 3.0) -> None:
        self.spacing = spacing_m
        self.lookahead = lookahead_spacings * spacing_m
        self._scans: deque[_BandScan] = deque()
        self._samples: deque[tuple[int, FloatArray]] = deque()
        self._accepted_to = -math.inf
        self._last_run = -math.inf
        self._next_id = 0
        self._head_m = -math.inf
        self.found = 0
        self.skipped: list[str] = []

    def add(self, scan: _BandScan, canopy_along_m: FloatArray) -> list[TreeJob]:
        self._scans.append(scan)
        self._head_m = max(self._head_m, scan.center_m)
        if canopy_along_m.size:
            self._samples.append((scan.index, canopy_along_m))
        head = self._head()
        if head - self._last_run < 2 * self.spacing:
            return []
        return self._run(final=False)

    def finish(self) -> list[TreeJob]:
        return self._run(final=True)

    def _head(self) -> float:
        """The farthest scan centre along the row so far."""
        return self._head_m

    def _run(self, *, final: bool) -> list[TreeJob]:
        head = self._head()
        self._last_run = head
        if not self._samples:
            return []
        along = np.concatenate([a for _, a in self._samples])
        limit = math.inf if final else head - self.lookahead
        spans = find_trees(along, nominal_spacing_m=self.spacing) if along.size else []
        jobs: list[TreeJob] = []
        for span in spans:
            if not (self._accepted_to < span.center_m <= limit):
                continue
            self.found += 1
            job = self._job(span.center_m, span.start_m, span.end_m)
            if job is not None:
                jobs.append(job)
        if not final and math.isfinite(limit):
            self._accepted_to = max(self._accepted_to, limit)
            keep_from = self._accepted_to - self.lookahead
            while self._scans and self._scans[0].center_m < keep_from - self.spacing:
                self._scans.popleft()
            while self._samples and self._samples[0][1].max() < keep_from:
                self._samples.popleft()
        return jobs

    def _job(self, center: float, start: float, end: float) -> TreeJob | None:
        best = min(self._scans, key=lambda s: abs(s.center_m - center), default=None)
        if best is None or abs(best.center_m - center) > self.spacing / 2:
            self.skipped.append(f"tree at {center:.2f} m: no scan centred within half a spacing")
            return None
        sel = (best.along_m >= start) & (best.along_m <= end)
        if np.count_nonzero(sel) < 10:
            self.skipped.append(f"tree at {center:.2f} m: reference scan {best.index} holds too few points")
            return None
        tree_id = self._next_id
        self._next_id += 1
        frame = TreeFrame(tree_id, best.t_ref_s, best.points[sel], best.times_s[sel])
        times = frame.point_times_s
        assert times is not None
        # Not deskewed, the frame's points are the raw ones: the same array, sent to a worker once.
        raw = frame.points_body if best.points is best.raw else best.raw[sel]
        return TreeJob(frame, raw, times, center)


# ----------------------------------------------------------------------------------------- engine
def _spacing(info: DriveInfo, config: ReplayConfig) -> float:
    if config.nominal_spacing_m is not None:
        return config.nominal_spacing_m
    import json

    sim = info.metadata.get("canopycorr.simulation", {})
    for key in ("tree_spacing_m",):
        if key in sim:
            return float(sim[key])
    cfg = sim.get("config")
    if cfg:
        try:
            value = json.loads(cfg).get("tree_spacing_m")
            if value:
                return float(value)
        except (ValueError, AttributeError):
            pass
    return DEFAULT_SPACING_M


def pipeline_config(config: ReplayConfig) -> PipelineConfig:
    """The pipeline's settings: the tree frame is already cut to the tree, the ROI keeps the band."""
    roi = Roi(x=(-5.0, 5.0), y=config.row_band_y, z=config.band_z)
    return PipelineConfig(
        roi=roi,
        distances_m=tuple(config.distances_m),
        models=tuple(config.models),
        distance_method=config.distance_method,
        seed=config.seed,
        boundary_thin_m=config.boundary_thin_m,
        deskew=False,
    )


@dataclass(frozen=True, eq=False)
class BandCut:
    """The target-row band of one scan as measured: velodyne-frame points and time offsets.

    This is all the tree finding needs of a scan, about a fifth of its points; the rest of the
    scan is only logged.
    """

    index: int
    t0_s: float
    points: NDArray[np.float32]
    dt_s: NDArray[np.float32]


def band_cut(scan: Scan, mount: Transform, config: ReplayConfig) -> BandCut | None:
    """The scan's points inside the band (float32 in the velodyne frame mapped by the mount)."""
    if scan.points.shape[0] == 0:
        return None
    rot, trans = mount.rotation.astype(np.float32), mount.translation.astype(np.float32)
    (y0, y1), (z0, z1) = config.row_band_y, config.band_z
    yb = scan.points @ rot[1] + trans[1]
    zb = scan.points @ rot[2] + trans[2]
    band = (yb >= y0) & (yb <= y1) & (zb >= z0) & (zb <= z1)
    if not band.any():
        return None
    return BandCut(scan.index, scan.t0_s, scan.points[band], scan.dt_s[band])


def band_from_cut(
    cut: BandCut, mount: Transform, timeline: InsTimeline, config: ReplayConfig
) -> tuple[_BandScan, FloatArray] | None:
    """A band cut in base_link with times and along-row coordinates, deskewed if asked."""
    times = cut.t0_s + cut.dt_s.astype(np.float64)
    body = mount.apply(cut.points.astype(np.float64))
    inside = (times >= timeline.t_start) & (times <= timeline.t_end)
    if not inside.all():
        body, times = body[inside], times[inside]
    if body.shape[0] == 0:
        return None
    try:
        canopy = body[:, 2] >= config.canopy_min_z
        t_ref = float(np.median(times[canopy])) if canopy.any() else float(np.median(times))
        along = timeline.distance_at(times) + body[:, 0]
        points = body
        if config.deskew:
            rot_i, pos = timeline.poses_at(times, step_s=VLP16_FIRING_SEQUENCE_S)
            ref = timeline.pose_at(t_ref)
            points = (np.einsum("nij,nj->ni", rot_i, body) + pos - ref.translation) @ ref.rotation
        center = float(np.median(along[canopy])) if canopy.any() else float(timeline.distance_at(t_ref))
    except CanopycorrError:
        return None
    return _BandScan(cut.index, t_ref, center, points, body, times, along), along[canopy]


def band_scan(
    scan: Scan, mount: Transform, timeline: InsTimeline, config: ReplayConfig
) -> tuple[_BandScan, FloatArray] | None:
    """The scan's target-row band in base_link, its along-row coordinates, deskewed if asked."""
    cut = band_cut(scan, mount, config)
    return None if cut is None else band_from_cut(cut, mount, timeline, config)


def _scan_distance(timeline: InsTimeline, scan: Scan) -> float:
    t = scan.t_s
    if timeline.t_start <= t <= timeline.t_end:
        try:
            return float(timeline.distance_at(t))
        except CanopycorrError:
            return math.nan
    return math.nan


def run_replay(
    path: str | Path,
    config: ReplayConfig,
    sink: ReplaySink | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> ReplayOutput:
    """Replay a drive: every tree through the pipeline (and the truth), every stage to ``sink``.

    This process reads, decodes, logs, cuts the bands and finds the trees; with ``workers > 0``
    the trees go to that many worker processes (:mod:`replay.tree_worker`), and run here while
    their queue is full; with 0 they all run here.
    """
    path = Path(path)
    info = read_drive_info(path, recover=config.recover)
    in_process = config.workers == 0
    if not in_process:
        _warm_up_workers()
    timeline: InsTimeline | None = None
    ins_source = "none"
    times = drive_times(path, recover=config.recover)  # device time from the raw bytes
    if times.ins is not None:
        ins_source = times.ins.source
        timeline = build_timeline(times.ins, max_gap_s=config.ins_max_gap_s)
        release_free_memory()  # the samples and the timeline's temporaries, several times its size
    times = replace(times, ins=None)  # a LiDAR-only capture is decoded and logged, no trees
    simulated = has_truth(path, recover=config.recover)
    start_ns, end_ns = window_ns(path, config.window, recover=config.recover)
    pconf = pipeline_config(config)
    spacing = _spacing(info, config)
    tracker = TreeTracker(spacing, config.lookahead_spacings)
    if sink is not None:
        sink.begin(info, timeline, config)

    pool = None
    truth = None
    outcomes: list[TreeOutcome] = []
    skipped: list[str] = []
    processed = 0
    in_main = 0  # trees this process ran itself while the pool's queue was full

    def handle(row_position_m: float, res: list[TreeOutcome] | str) -> None:
        nonlocal processed
        if isinstance(res, str):
            skipped.append(res)
            return
        processed += 1
        if sink is not None and timeline is not None:
            sink.tree(row_position_m, res, timeline)
        # Once logged, points, maps and polygons are dropped so memory does not grow with the drive.
        outcomes.extend(res if config.keep_points else [_light(o) for o in res])

    def run_here(job: TreeJob) -> None:
        nonlocal in_main
        assert timeline is not None
        res = score_tree(job, timeline, pconf)
        handle(job.row_position_m, res)
        in_main += not isinstance(res, str)  # a processed tree, not a skipped one

    def dispatch(jobs: Iterable[TreeJob]) -> None:
        """To the pool; while its queue is full this process runs the tree itself, so no core
        waits and no more processes than cores compete."""
        for job in jobs:
            job = with_truth(job, truth, pconf)
            if pool is None or not pool.offer(job):
                run_here(job)

    n_scans = n_points = 0
    worker_peak = worker_cpu = 0.0
    worker_rss: tuple[float, ...] = ()
    try:
        if timeline is not None and not in_process:
            from replay.decode_worker import context
            from replay.tree_worker import TreePool, TreeSetup

            pool = TreePool(TreeSetup(timeline, pconf), config.workers, context())
        if simulated:
            truth = TruthWindow(path, recover=config.recover)  # read once, here, for every tree
        for scan in _scans(path, config, start_ns, end_ns, info.lidar_model, times.lidar):
            n_scans += 1
            if n_scans % RELEASE_EVERY_SCANS == 0:
                release_free_memory()
            n_points += scan.points.shape[0]
            if sink is not None:
                sink.scan(scan, math.nan if timeline is None else _scan_distance(timeline, scan))
            if timeline is not None:
                band = band_scan(scan, info.mount, timeline, config)
                if band is not None:
                    dispatch(tracker.add(*band))
                if pool is not None:
                    for position, res in pool.ready():
                        handle(position, res)
            if progress is not None:
                progress(n_scans, scan.points.shape[0])
        if timeline is not None:
            dispatch(tracker.finish())
        if pool is not None:
            while (job := pool.take_back()) is not None:  # the last trees: this process helps too
                run_here(job)
            for position, res in pool.finish():
                handle(position, res)
            worker_peak, worker_cpu = pool.peak_mb, pool.cpu_s
            worker_rss = max(pool.reports, key=lambda r: r.jobs).rss_mb if pool.reports else ()
    finally:
        if pool is not None:
            with STOP.shielded("the tree worker processes"):
                pool.close()
    if config.recover and n_scans == 0:
        damaged = f"; {len(info.damage)} damaged chunk(s)/record(s) skipped" if info.damage else ""
        raise ReplayInputError(f"no readable LiDAR data recovered from {path}{damaged}")
    outcomes.sort(key=lambda o: (o.result.tree_id, o.result.model, o.result.distance_m))
    if sink is not None:
        sink.end(outcomes)
    stats = ReplayStats(
        scans=n_scans,
        points=n_points,
        trees_found=tracker.found,
        trees_processed=processed,
        skipped=tuple(tracker.skipped + skipped),
        ins_source=ins_source,
        simulated=simulated,
        time_notes=times.notes,
        worker_peak_mb=worker_peak,
        worker_cpu_s=worker_cpu,
        worker_rss_mb=worker_rss,
        trees_in_main=in_main if pool is not None else 0,
        damaged=info.damage,
    )
    return ReplayOutput(outcomes, stats, info, timeline)


def _scans(
    path: Path,
    config: ReplayConfig,
    start_ns: int | None,
    end_ns: int | None,
    recorded_model: str | None,
    time_base: LidarTimeBase,
) -> Iterator[Scan]:
    """Decoded scans; the model is the override, else the one the recorder wrote, else detected."""
    model = config.lidar_model
    if model is None and recorded_model is not None and is_decoder_model(recorded_model):
        model = recorded_model
    if not config.decode_in_worker:
        yield from iter_scans(
            path, start_ns=start_ns, end_ns=end_ns, recover=config.recover, model=model, time_base=time_base
        )
        return
    from replay.decode_worker import scans_in_worker

    yield from scans_in_worker(
        path, start_ns=start_ns, end_ns=end_ns, recover=config.recover, model=model, time_base=time_base
    )


def _warm_up_workers() -> None:
    """Start the fork server now, so its imports overlap reading the INS, not the first tree."""
    from multiprocessing import forkserver

    from replay.decode_worker import context

    context()
    forkserver.ensure_running()


def default_workers() -> int:
    """One tree worker per core beside the main process's: the main process reads, decodes and
    logs, and runs trees itself whenever the workers' queue is full, so every core is busy with
    no more processes than cores."""
    return max(1, (os.cpu_count() or 2) - 1)


__all__ = [
    "DEFAULT_MODEL",
    "MAX_DISTANCE_M",
    "ReplayConfig",
    "ReplayOutput",
    "ReplaySink",
    "ReplayStats",
    "TreeJob",
    "TreeOutcome",
    "TreeTracker",
    "default_workers",
    "pipeline_config",
    "run_replay",
    "run_tree",
    "score_tree",
    "with_truth",
]
