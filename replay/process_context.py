"""How the replay's worker processes start: forked from a clean server, its imports done once.

The fork server holds none of the main process's threads (Rerun's, the pool's) and imports only
what a tree worker needs (:data:`PRELOAD`), once: every worker forked from it starts warm. Started
early (:func:`start_fork_server`, before the main process's own heavy imports), its imports run
on the other core while the main process imports, reads the INS and opens the recording.
Ending it (:func:`end_fork_server`) ends every process it forked; :func:`release_queues` closes a
worker's queues so that nothing left in them holds up this process's exit.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import threading
import time
from multiprocessing.context import BaseContext
from typing import Any

#: The fork server's imports (:mod:`replay.worker_imports`): the tree worker's modules (the
#: pipeline, the truth scoring) and the decoding process's (the reader, velodyne-decoder), not the
#: engine or Rerun, which neither uses; frozen, so that no worker collects what it inherits.
PRELOAD = ("replay.worker_imports",)
_POLL_S = 0.5


def context() -> BaseContext:
    """Processes forked from a clean server (none of the main process's threads, e.g. Rerun's)."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(PRELOAD))
    return ctx


def start_fork_server() -> None:
    """Start the fork server now (if not running), so its imports overlap the caller's work."""
    from multiprocessing import forkserver

    context()
    forkserver.ensure_running()


def end_fork_server() -> None:
    """Kill this process's multiprocessing fork server, if it runs, and any child it has just
    forked (the next start starts another: ``ForkServer.ensure_running`` notices a dead one).

    The server is stopped first, so it forks nothing more, then every process it forked is killed:
    a child forked for a start in progress would otherwise outlive this process and fail to
    unpickle its queues, with a traceback; and once the server is gone, the others' owners could
    no longer end them (a fork server's child reports its exit through the server: with the server
    gone, it reads as exited with code 255 while it still runs)."""
    from multiprocessing import forkserver

    pid = getattr(getattr(forkserver, "_forkserver", None), "_forkserver_pid", None)
    if pid is None:
        return
    with contextlib.suppress(OSError):
        os.kill(pid, signal.SIGSTOP)
    for child in _children(pid):
        with contextlib.suppress(OSError):
            os.kill(child, signal.SIGKILL)
    with contextlib.suppress(OSError):
        os.kill(pid, signal.SIGKILL)


def _children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux's ``/proc``; none where it cannot say)."""
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(p) for p in f.read().split()]
    except (OSError, ValueError):
        return []


def release_queues(*queues: Any) -> None:
    """Close queues no process reads or writes any more, without waiting for their feeder threads.

    Items still buffered (after a failure or a stop) must not keep this process from exiting, and
    a stop that landed in a first put (while the queue starts its feeder, before it registers the
    feeder's close) leaves a feeder that Python's exit handler would otherwise join for ever."""
    for q in queues:
        q.cancel_join_thread()
        q.close()


def watch_parent(parent_pid: int) -> None:
    """End this worker process when the main process is gone (it may not have ended the worker:
    SIGKILL), instead of waiting forever on a pipe or queue whose other end it holds too."""

    def watch() -> None:
        while True:
            time.sleep(_POLL_S)
            try:
                os.kill(parent_pid, 0)
            except (ProcessLookupError, PermissionError):  # gone (or another user's process now)
                os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


__all__ = ["PRELOAD", "context", "end_fork_server", "release_queues", "start_fork_server", "watch_parent"]
