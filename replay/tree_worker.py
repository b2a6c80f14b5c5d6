"""The per-tree stages of a replay in worker processes: tree jobs in, tree outcomes out.

The main process reads, decodes (or, in ``canopycorr replay``, receives from the decoding process:
:mod:`replay.decode_worker`) and logs every rotation, cuts out the target-row band and finds the
trees; each tree then becomes a :class:`~replay.tree_stage.TreeJob` (its reference scan's points)
and goes to a pool of worker processes, which run the pipeline (crop, ground, correction,
density, boundaries, off-target) and, on simulated drives, score it against the stretch of the
truth track the job carries (held once, in the main process: :mod:`replay.truth_window`). The per-tree
work is most of a replay's: with one worker per core beside the main process's, and the main
process running a tree itself whenever the queue is full, every core is busy.

Jobs travel through one bounded queue (a slow pool holds the reader back instead of queueing
the drive in memory); outcomes come back with their row position, in whatever order the workers
finish them, and are logged as they come. Any failure in a worker comes back as one line and is
raised in the main process.
"""

from __future__ import annotations

import os
import queue
import resource
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from multiprocessing.context import BaseContext
from typing import Any

from canopycorr.pipeline import PipelineConfig
from canopycorr.timeline import InsTimeline
from replay.errors import ReplayError
from replay.memory import peak_rss_mb, release_free_memory, rss_mb
from replay.process_context import end_fork_server, release_queues, watch_parent
from replay.tree_stage import TreeJob, TreeOutcome, score_tree

#: Tree jobs queued per worker (about 0.3 MB each) before the main process runs one itself: enough
#: that a worker never waits while the main process is busy decoding or running a tree.
JOBS_QUEUED_PER_WORKER = 8
#: A worker notes its resident memory every this many trees (the report shows it stays flat).
RSS_EVERY_JOBS = 25
_POLL_S = 0.5
#: Closing waits this long for a worker to end after SIGTERM, then kills it.
_JOIN_S = 2.0


class TreeProcessError(ReplayError):
    """A tree worker failed; the message is its one-line reason."""


@dataclass(frozen=True)
class TreeWorkerReport:
    """What each worker reports once the last job is done."""

    jobs: int
    peak_mb: float
    cpu_s: float
    rss_mb: tuple[float, ...]  # resident memory after every RSS_EVERY_JOBS trees


@dataclass(frozen=True)
class TreeSetup:
    """Everything a worker needs besides the jobs (which carry their stretch of truth)."""

    timeline: InsTimeline
    pipeline: PipelineConfig


def _serve(setup: TreeSetup, inbox: Any, outbox: Any, parent_pid: int) -> None:
    # Ctrl-C reaches the whole process group: the main process coordinates the stop (it ends
    # the workers when it closes the pool), so a worker never dies half-way through a put.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch_parent(parent_pid)
    try:
        # Rebuilding the timeline from its pickle leaves freed temporaries of a few times its size
        # (its interpolator): handed back, so the worker's memory is what it holds.
        release_free_memory()
        jobs = 0
        samples: list[float] = []
        while (job := inbox.get()) is not None:
            # Only the row position goes back with the outcomes, not the job's points.
            outbox.put(("tree", (job.row_position_m, score_tree(job, setup.timeline, setup.pipeline))))
            jobs += 1
            if jobs % RSS_EVERY_JOBS == 0:
                if (now := rss_mb()) is not None:
                    samples.append(now)
                release_free_memory()
        use = resource.getrusage(resource.RUSAGE_SELF)
        cpu = use.ru_utime + use.ru_stime
        outbox.put(("done", TreeWorkerReport(jobs, peak_rss_mb(), cpu, tuple(samples))))
    except BaseException as exc:  # everything goes back as one line; the main process raises it
        outbox.put(("error", f"{type(exc).__name__}: {exc}"))


class TreePool:
    """Client side: start the workers, feed them tree jobs, collect outcomes as they come."""

    def __init__(self, setup: TreeSetup, workers: int, ctx: BaseContext) -> None:
        if workers < 1:
            raise ValueError(f"a tree pool needs at least one worker, got {workers}")
        self._inbox = ctx.Queue(maxsize=JOBS_QUEUED_PER_WORKER * workers)
        self._outbox = ctx.Queue()
        self._procs = [
            ctx.Process(target=_serve, args=(setup, self._inbox, self._outbox, os.getpid()), daemon=True)  # type: ignore[attr-defined]
            for _ in range(workers)
        ]
        # Started from a thread: the fork server may still be importing, and the reader need not wait.
        self._closing = threading.Event()
        self._starter = threading.Thread(target=self._start, name="tree-pool-start", daemon=True)
        self._starter.start()
        self.reports: list[TreeWorkerReport] = []

    def _start(self) -> None:
        for proc in self._procs:
            if self._closing.is_set():  # closed while the fork server was still importing
                return
            try:
                proc.start()
            except (OSError, EOFError):
                if self._closing.is_set():  # the fork server was ended by close(): expected
                    return
                raise

    def offer(self, job: TreeJob) -> bool:
        """Queue a tree job if there is room now; whether it was."""
        try:
            self._inbox.put_nowait(job)
        except queue.Full:
            self._check_alive()
            return False
        return True

    def take_back(self) -> TreeJob | None:
        """A queued job no worker has taken yet (for the main process to run), or None."""
        try:
            job: TreeJob | None = self._inbox.get_nowait()
        except queue.Empty:
            return None
        return job

    def send(self, job: TreeJob | None) -> None:
        """Queue a tree job (None: one worker's end), waiting while the queue is full."""
        while True:
            try:
                self._inbox.put(job, timeout=_POLL_S)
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
        """Signal the end to every worker, then every remaining outcome until all have reported."""
        for _ in self._procs:
            self.send(None)
        while len(self.reports) < len(self._procs):
            try:
                item = self._outbox.get(timeout=_POLL_S)
            except queue.Empty:
                self._check_alive()
                continue
            out = self._take(item)
            if out is not None:
                yield out
        for proc in self._procs:
            proc.join()

    def close(self) -> None:
        """End every worker within a bounded time (terminate, then kill) and release the queues,
        whatever state they are in: after a failure or a stop signal as after :meth:`finish`."""
        # A start in progress waits for the fork server's imports (seconds under load). Rather
        # than wait, or leave a worker to be forked after this process is gone (it would fail to
        # unpickle its queues, with a traceback), the fork server is ended: no worker is forked.
        self._closing.set()
        self._starter.join(timeout=_POLL_S)
        if self._starter.is_alive():
            end_fork_server()
            self._starter.join(timeout=_JOIN_S)
        started = [p for p in self._procs if p.pid is not None]
        for proc in started:
            if proc.is_alive():
                proc.terminate()
        deadline = time.monotonic() + _JOIN_S
        for proc in started:
            proc.join(timeout=max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=_JOIN_S)
        release_queues(self._inbox, self._outbox)  # no worker reads them any more

    @property
    def peak_mb(self) -> float:
        """The largest worker's peak memory (MB)."""
        return max((r.peak_mb for r in self.reports), default=0.0)

    @property
    def cpu_s(self) -> float:
        """CPU seconds of all workers together."""
        return sum(r.cpu_s for r in self.reports)

    def _take(self, item: tuple[str, Any]) -> tuple[float, list[TreeOutcome] | str] | None:
        kind, payload = item
        if kind == "tree":
            return payload
        if kind == "done":
            self.reports.append(payload)
            return None
        raise TreeProcessError(f"tree worker: {payload}")

    def _check_alive(self) -> None:
        if self._starter.is_alive():  # still starting (the fork server imports): nothing to check yet
            return
        for proc in self._procs:
            if proc.pid is None:
                raise TreeProcessError("a tree worker could not be started")
            if proc.is_alive() or proc.exitcode == 0:
                continue
            try:  # its last word, if it left one
                item = self._outbox.get_nowait()
            except queue.Empty:
                item = ("error", f"exited with code {proc.exitcode}")
            self._take(item)
            raise TreeProcessError(f"tree worker exited with code {proc.exitcode}")
