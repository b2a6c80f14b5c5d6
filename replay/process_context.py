"""How the replay's worker processes start: forked from a clean server, its imports done once.

The fork server holds none of the main process's threads (Rerun's, the pool's) and imports only
what a tree worker needs (:data:`PRELOAD`), once: every worker forked from it starts warm. Started
early (:func:`start_fork_server`, before the main process's own heavy imports), its imports run
on the other core while the main process imports, reads the INS and opens the recording.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from multiprocessing.context import BaseContext

#: The fork server's imports: the tree worker's modules (the pipeline, the truth scoring) and the
#: decoding process's (the reader, velodyne-decoder), not the engine or Rerun, which neither uses.
PRELOAD = ("replay.tree_worker", "replay.decode_worker")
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


__all__ = ["PRELOAD", "context", "start_fork_server", "watch_parent"]
