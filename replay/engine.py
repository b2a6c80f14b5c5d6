"""The replay loop: every rotation of a source through the band cut and the tree finder, every tree
through the pipeline, in one streaming pass.

Each decoded rotation goes to the sink (raw points) and is cut down to the target-row band
(:mod:`replay.band`); once the vehicle is a few tree spacings past a tree, the tree becomes a
:class:`~replay.tree_stage.TreeJob` and runs through the pipeline and, on simulated drives, is
scored against the truth (:mod:`replay.tree_stage`). With ``workers > 0`` the per-tree work runs
in that many worker processes (:mod:`replay.tree_worker`), overlapping the reading and decoding
here, and here whenever their queue is full; the truth track is read lazily where the trees are
(:mod:`replay.truth_window`). The input is any :class:`~replay.source.ScanSource`: a recorded
drive (:class:`~replay.source.DriveSource`), later a live one.
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
from multiprocessing import forkserver
from pathlib import Path
from typing import Protocol

from canopycorr.timeline import InsTimeline
from recorder import logformat as lf
from recorder.stopping import STOP
from replay.band import TreeTracker, band_scan, scan_distance
from replay.config import (
    DEFAULT_MODEL,
    DEFAULT_SPACING_M,
    MAX_DISTANCE_M,
    ReplayConfig,
    default_workers,
    pipeline_config,
)
from replay.decode_worker import context
from replay.drive_info import DriveFacts
from replay.errors import ReplayInputError
from replay.ins import build_timeline
from replay.lidar import Scan, is_decoder_model
from replay.memory import release_free_memory
from replay.source import DriveSource, ScanSource
from replay.stages import BandStage
from replay.tree_stage import TreeJob, TreeOutcome, light, run_tree, score_tree, truth_ready, with_truth
from replay.tree_worker import TreePool, TreeSetup

#: Freed heap memory goes back to the system every this many rotations (about 13 s of drive):
#: without it resident memory creeps up with the drive's length (replay.memory).
RELEASE_EVERY_SCANS = 64


@dataclass(frozen=True)
class ReplayStats:
    """The replay's counts and notes: what was read, found, processed, skipped and where."""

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
    """The outcomes of every tree, the stats, the drive's facts and the INS timeline."""

    outcomes: list[TreeOutcome]
    stats: ReplayStats
    info: DriveFacts
    timeline: InsTimeline | None


class ReplaySink(Protocol):
    """Where the replay's stages go (the Rerun logger, or nothing for headless checks)."""

    def begin(self, info: DriveFacts, timeline: InsTimeline | None, config: ReplayConfig) -> None: ...

    def scan(self, scan: Scan, distance_m: float) -> None: ...

    def tree(self, row_position_m: float, outcomes: list[TreeOutcome], timeline: InsTimeline) -> None: ...

    def end(self, outcomes: list[TreeOutcome]) -> None: ...


def _spacing(info: DriveFacts, config: ReplayConfig) -> float:
    """Tree spacing: the option, else the simulator's record of the drive, else the default."""
    if config.nominal_spacing_m is not None:
        return config.nominal_spacing_m
    sim = info.metadata.get(lf.METADATA_SIMULATION, {})
    if "tree_spacing_m" in sim:
        return float(sim["tree_spacing_m"])
    cfg = sim.get("config")
    if cfg:
        try:
            value = json.loads(cfg).get("tree_spacing_m")
            if value:
                return float(value)
        except (ValueError, AttributeError):
            pass
    return DEFAULT_SPACING_M


def _model(config: ReplayConfig, recorded_model: str | None) -> str | None:
    """The decoder model: the override, else the one the recorder wrote (if known), else detected."""
    model = config.lidar_model
    if model is None and recorded_model is not None and is_decoder_model(recorded_model):
        model = recorded_model
    return model


def decode_ahead(source: ScanSource, config: ReplayConfig) -> None:
    """Start a drive's decoding process before the replay (when it decodes in one): it resolves
    the device times and decodes ahead while this process opens the recording; :func:`run_replay`
    on the same source and config takes both up (:meth:`DriveSource.decode_ahead`)."""
    if isinstance(source, DriveSource) and config.decode_in_worker:
        start_ns, end_ns = source.window_ns(config.window)
        source.decode_ahead(start_ns=start_ns, end_ns=end_ns, model=_model(config, source.info.lidar_model))


def run_replay(
    source: ScanSource | str | Path,
    config: ReplayConfig,
    sink: ReplaySink | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    stages: Sequence[BandStage] = (),
) -> ReplayOutput:
    """Replay a source: every tree through the pipeline (and the truth), every stage to ``sink``.

    ``source`` is a :class:`~replay.source.ScanSource` (a path is opened here, once, as a
    :class:`~replay.source.DriveSource` in ``config.recover`` mode). This process reads, decodes,
    logs, cuts the bands and finds the trees; with ``workers > 0`` the trees go to that many
    worker processes (:mod:`replay.tree_worker`), and run here while their queue is full; with 0
    they all run here. Each of ``stages`` sees every band scan, then the end (:mod:`replay.stages`).
    """
    if isinstance(source, (str, Path)):
        source = DriveSource.open(source, recover=config.recover)
    info = source.info
    in_process = config.workers == 0
    if not in_process:
        _warm_up_workers()
    timeline: InsTimeline | None = None
    ins_source = "none"
    times = source.times()  # device time from the raw bytes
    if times.ins is not None:
        ins_source = times.ins.source
        timeline = build_timeline(times.ins, max_gap_s=config.ins_max_gap_s)
        release_free_memory()  # the samples and the timeline's temporaries, several times its size
    times = replace(times, ins=None)  # a LiDAR-only capture is decoded and logged, no trees
    simulated = source.simulated
    start_ns, end_ns = source.window_ns(config.window)
    pconf = pipeline_config(config)
    spacing = _spacing(info, config)
    tracker = TreeTracker(spacing, config.lookahead_spacings)
    if sink is not None:
        sink.begin(info, timeline, config)

    pool = None
    truth = None
    outcomes: list[TreeOutcome] = []
    skipped: list[tuple[float, str]] = []  # (row position, why): in row order at the end
    processed = 0
    in_main = 0  # trees this process ran itself while the pool's queue was full

    def handle(row_position_m: float, res: list[TreeOutcome] | str) -> None:
        nonlocal processed
        if isinstance(res, str):
            skipped.append((row_position_m, res))
            return
        processed += 1
        if sink is not None and timeline is not None:
            sink.tree(row_position_m, res, timeline)
        # Once logged, points, maps and polygons are dropped so memory does not grow with the drive.
        outcomes.extend(res if config.keep_points else [light(o) for o in res])

    def run_here(job: TreeJob) -> None:
        nonlocal in_main
        assert timeline is not None
        res = score_tree(job, timeline, pconf)
        handle(job.row_position_m, res)
        in_main += not isinstance(res, str)  # a processed tree, not a skipped one

    waiting: deque[TreeJob] = deque()  # found, in row order, their stretch of truth not yet read

    def dispatch(jobs: Iterable[TreeJob], *, final: bool = False) -> None:
        """To the pool, each once its stretch of truth has arrived (a window fed by the decoding
        has it, read ahead, by the time the tree is found); while the pool's queue is full
        this process runs the tree itself, so no core waits and no more processes than cores
        compete. ``final``: the drive has been read, every stretch is there (or in the file)."""
        waiting.extend(jobs)
        while waiting and (final or truth_ready(waiting[0], truth, pconf)):
            job = with_truth(waiting.popleft(), truth, pconf)
            if pool is None or not pool.offer(job):
                run_here(job)

    n_scans = n_points = 0
    worker_peak = worker_cpu = 0.0
    worker_rss: tuple[float, ...] = ()
    scans: Iterator[Scan] | None = None
    try:
        if timeline is not None and not in_process:
            # Shielded: a stop signal is raised once the pool is held here, so the finally ends it.
            with STOP.shielded("the tree worker processes"):
                pool = TreePool(TreeSetup(timeline, pconf), config.workers, context())
        # Read once, here, for every tree (None: no truth); fed by the decoding where it can be.
        truth = source.truth_window(fed=True)
        scans = source.scans(
            start_ns=start_ns,
            end_ns=end_ns,
            model=_model(config, info.lidar_model),
            time_base=times.lidar,
            in_worker=config.decode_in_worker,
        )
        for scan in scans:
            n_scans += 1
            if n_scans % RELEASE_EVERY_SCANS == 0:
                release_free_memory()
            n_points += scan.points.shape[0]
            timeline = source.scan_timeline(timeline)  # a file's: the one built above; a live one grows
            if sink is not None:
                sink.scan(scan, math.nan if timeline is None else scan_distance(timeline, scan))
            if timeline is not None:
                band = band_scan(scan, info.mount, timeline, config)
                if band is not None:
                    if config.trees:
                        dispatch(tracker.add(*band))
                    for stage in stages:
                        stage.add(band[0], timeline)
                elif waiting:
                    dispatch(())
                if pool is not None:
                    for position, res in pool.ready():
                        handle(position, res)
            if progress is not None:
                progress(n_scans, scan.points.shape[0])
        if timeline is not None:
            if config.trees:
                dispatch(tracker.finish(), final=True)
            for stage in stages:
                stage.finish(timeline)
        if pool is not None:
            while (job := pool.take_back()) is not None:  # the last trees: this process helps too
                run_here(job)
            for position, res in pool.finish():
                handle(position, res)
            worker_peak, worker_cpu = pool.peak_mb, pool.cpu_s
            worker_rss = max(pool.reports, key=lambda r: r.jobs).rss_mb if pool.reports else ()
    finally:
        # A stopped replay ends the decoding now (its process, its shared memory), not when the
        # suspended generator is collected: an exiting process never collects it.
        close_scans = getattr(scans, "close", None)
        if close_scans is not None:
            with STOP.shielded("the decoding process"):
                close_scans()
        if pool is not None:
            with STOP.shielded("the tree worker processes"):
                pool.close()
    if source.recover and n_scans == 0:
        damaged = f"; {len(info.damage)} damaged chunk(s)/record(s) skipped" if info.damage else ""
        raise ReplayInputError(f"no readable LiDAR data recovered from {source.label}{damaged}")
    outcomes.sort(key=lambda o: (o.result.tree_id, o.result.model, o.result.distance_m))
    if sink is not None:
        sink.end(outcomes)
    stats = ReplayStats(
        scans=n_scans,
        points=n_points,
        trees_found=tracker.found,
        trees_processed=processed,
        # Trees the pipeline skipped in row order, not in the order the workers finished them.
        skipped=tuple(tracker.skipped + [why for _, why in sorted(skipped, key=lambda s: s[0])]),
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


def _warm_up_workers() -> None:
    """Start the fork server now, so its imports overlap reading the INS, not the first tree."""
    context()
    forkserver.ensure_running()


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
    "decode_ahead",
    "default_workers",
    "pipeline_config",
    "run_replay",
    "run_tree",
    "score_tree",
    "with_truth",
]
