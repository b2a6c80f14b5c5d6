"""The ``local`` engine: drives in worker processes of the standard library, no Ray needed.

``jobs`` worker processes (``spawn``: a fresh interpreter, none of this process's threads) each run
one drive at a time. A worker that dies mid-drive (killed, out of memory) breaks the whole pool
(``BrokenProcessPool``): the drives that had not finished are resubmitted to a new pool, each up
to ``retries`` times; a drive unfinished through more pool breaks than that is a failure row.
Ctrl-C (or SIGTERM) stops the batch: workers ignore SIGINT (the terminal sends it to the whole
process group) and are stopped with SIGTERM, which raises :class:`BatchInterrupted` in them so
their clean-ups run; any worker still alive after a grace period is killed.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from replay.batch.errors import BatchInterrupted
from replay.batch.task import DriveOutcome

T = TypeVar("T")
#: How long stopped workers get to clean up before they are killed.
STOP_GRACE_S = 10.0


_in_task = False


def _raise_interrupted(_signum: int, _frame: Any) -> None:
    if not _in_task:
        os._exit(130)  # idle: nothing to clean up
    raise BatchInterrupted()


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _raise_interrupted)


def _run_guarded(fn: Callable[[T], DriveOutcome], task: T) -> DriveOutcome:
    global _in_task
    _in_task = True
    try:
        return fn(task)
    except BatchInterrupted:
        os._exit(130)  # clean-ups ran on the way here; the pool must not start another drive
    finally:
        _in_task = False


def _stop(pool: ProcessPoolExecutor) -> None:
    """Stop every worker: SIGTERM (clean-ups run), then SIGKILL after the grace period."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    deadline = time.monotonic() + STOP_GRACE_S
    for proc in procs:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()
            proc.join(5.0)


def run_local(
    fn: Callable[[T], DriveOutcome],
    tasks: Sequence[T],
    names: Sequence[str],
    *,
    jobs: int,
    retries: int,
    on_done: Callable[[DriveOutcome], None],
) -> None:
    """Run ``fn`` on every task in ``jobs`` processes; ``on_done`` gets each outcome as it comes."""
    pending = dict(zip(names, tasks, strict=True))
    breaks = dict.fromkeys(names, 0)
    ctx = mp.get_context("spawn")
    while pending:
        pool = ProcessPoolExecutor(
            max_workers=max(1, min(jobs, len(pending))), mp_context=ctx, initializer=_worker_init
        )
        futures: dict[Future[DriveOutcome], str] = {}
        broken = False
        try:
            futures = {pool.submit(_run_guarded, fn, task): name for name, task in pending.items()}
            waiting = set(futures)
            while waiting:
                done, waiting = wait(waiting, timeout=1.0, return_when=FIRST_COMPLETED)
                for fut in done:
                    name = futures[fut]
                    try:
                        outcome = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    pending.pop(name)
                    on_done(outcome)
                if broken:
                    break
        except BaseException:
            _stop(pool)
            raise
        if not broken:
            pool.shutdown(wait=True)
            continue
        _stop(pool)
        for name in list(pending):
            breaks[name] += 1
            if breaks[name] > retries:
                task = pending.pop(name)
                path = str(getattr(getattr(task, "drive", None), "path", name))
                on_done(
                    DriveOutcome(
                        name,
                        path,
                        error=f"its worker process died on each of {breaks[name]} attempts "
                        "(killed or out of memory)",
                    )
                )
