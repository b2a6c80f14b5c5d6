"""The tree stages of a replay in a second process: band scans in, tree outcomes out.

The main process reads, decodes and logs every rotation and cuts out the target-row band (a
fifth of the points); everything after that (base_link, times, along-row coordinates, tree
finding, the per-tree pipeline and, on simulated drives, the scoring against the truth track,
the first thing sent) runs here, on the other core. Band cuts travel through a bounded queue, so
a slow tree process holds the reader back instead of queueing the drive in memory; outcomes come
back with their row position for logging. Any failure here comes back as one line and is raised
in the main process.
"""

from __future__ import annotations

import queue
import resource
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from multiprocessing.context import BaseContext
from pathlib import Path
from typing import Any

from canopycorr.frames import Transform
from canopycorr.pipeline import PipelineConfig
from canopycorr.timeline import InsTimeline
from replay.engine import BandCut, ReplayConfig, TreeJob, TreeOutcome, TreeTracker, band_from_cut, run_tree
from replay.reader import TruthTrack, read_truth
from replay.truth import TruthPoses

#: Band cuts queued for the tree process (about 100 kB each) before the reader waits: enough for
#: the reader to keep going while the tree process starts (about 0.2 s of scans; ~7 MB),
#: bounded whatever the drive's length.
MAX_CUTS_QUEUED = 64
_POLL_S = 0.5


class TreeProcessError(RuntimeError):
    """The tree process failed; the message is its one-line reason."""


@dataclass(frozen=True)
class TreeProcessReport:
    """What the tree process reports once the last band is done."""

    trees_found: int
    skipped: tuple[str, ...]
    simulated: bool
    peak_mb: float
    cpu_s: float


@dataclass(frozen=True)
class TreeSetup:
    """Everything the tree process needs besides the band cuts."""

    timeline: InsTimeline
    pipeline: PipelineConfig
    replay: ReplayConfig
    mount: Transform
    spacing_m: float


def truth_poses(path: str | Path, *, recover: bool = False) -> TruthPoses | None:
    """The drive's truth track ready for interpolation, or None (not simulated, or too short)."""
    track = read_truth(path, recover=recover)
    if track is None or track.t_s.size < 2:
        return None
    return TruthPoses(track.t_s, track.rotation, track.translation)


def _serve(setup: TreeSetup, inbox: Any, outbox: Any) -> None:
    try:
        track: TruthTrack | None = inbox.get()  # the first message: the truth track (or None)
        truth = (
            None
            if track is None or track.t_s.size < 2
            else TruthPoses(track.t_s, track.rotation, track.translation)
        )
        tracker = TreeTracker(setup.spacing_m, setup.replay.lookahead_spacings)

        def run(jobs: list[TreeJob]) -> None:
            for job in jobs:
                # Only the row position goes back with the outcomes, not the job's points.
                outbox.put(
                    ("tree", (job.row_position_m, run_tree(job, setup.timeline, truth, setup.pipeline)))
                )

        while (cut := inbox.get()) is not None:
            band = band_from_cut(cut, setup.mount, setup.timeline, setup.replay)
            if band is not None:
                run(tracker.add(*band))
        run(tracker.finish())
        use = resource.getrusage(resource.RUSAGE_SELF)
        report = TreeProcessReport(
            tracker.found,
            tuple(tracker.skipped),
            truth is not None,
            use.ru_maxrss / 1024,
            use.ru_utime + use.ru_stime,
        )
        outbox.put(("done", report))
    except BaseException as exc:  # everything goes back as one line; the main process raises it
        outbox.put(("error", f"{type(exc).__name__}: {exc}"))


class TreeProcess:
    """Client side: start the process, feed it band cuts, collect outcomes as they come."""

    def __init__(self, setup: TreeSetup, truth: TruthTrack | None, ctx: BaseContext) -> None:
        self._inbox = ctx.Queue(maxsize=MAX_CUTS_QUEUED)
        self._inbox.put(truth)  # through the queue, so this process lets go of it once sent
        self._outbox = ctx.Queue()
        self._proc = ctx.Process(target=_serve, args=(setup, self._inbox, self._outbox), daemon=True)  # type: ignore[attr-defined]
        # Started from a thread: the fork server may still be importing, and the reader need not wait.
        self._starter = threading.Thread(target=self._proc.start, name="tree-process-start", daemon=True)
        self._starter.start()
        self.report: TreeProcessReport | None = None

    def send(self, cut: BandCut | None) -> None:
        """Queue a band cut (None: no more), waiting while the queue is full."""
        while True:
            try:
                self._inbox.put(cut, timeout=_POLL_S)
                return
            except queue.Full:
                self._check_alive()

    def ready(self) -> Iterator[tuple[float, list[TreeOutcome] | str]]:
        """Outcomes finished so far, without waiting."""
        while True:
            try:
                item = self._outbox.get_nowait()
            except queue.Empty:
                return
            out = self._take(item)
            if out is not None:
                yield out

    def finish(self) -> Iterator[tuple[float, list[TreeOutcome] | str]]:
        """Signal the end, then every remaining outcome until the process reports."""
        self.send(None)
        while self.report is None:
            try:
                item = self._outbox.get(timeout=_POLL_S)
            except queue.Empty:
                self._check_alive()
                continue
            out = self._take(item)
            if out is not None:
                yield out
        self._proc.join()

    def close(self) -> None:
        self._starter.join()
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc.join()

    def _take(self, item: tuple[str, Any]) -> tuple[float, list[TreeOutcome] | str] | None:
        kind, payload = item
        if kind == "tree":
            return payload
        if kind == "done":
            self.report = payload
            return None
        raise TreeProcessError(f"tree process: {payload}")

    def _check_alive(self) -> None:
        self._starter.join()
        if not self._proc.is_alive():
            try:  # its last word, if it left one
                item = self._outbox.get_nowait()
            except queue.Empty:
                item = ("error", f"exited with code {self._proc.exitcode}")
            self._take(item)
            raise TreeProcessError(f"tree process exited with code {self._proc.exitcode}")
