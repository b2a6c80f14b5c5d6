"""How the replay's worker processes start: forked from a clean server, its imports done once.

The fork server holds none of the main process's threads (Rerun's, the pool's) and imports only
what a tree worker needs (:data:`PRELOAD`), once: every worker forked from it starts warm. Started
early (:func:`start_fork_server`, before the main process's own heavy imports), its imports run
on the other core while the main process imports, reads the INS and opens the recording.
"""

from __future__ import annotations

import multiprocessing as mp
from multiprocessing.context import BaseContext

#: The fork server's imports: the tree worker's modules (the pipeline, the truth scoring), not the
#: reader or the engine, which a worker running trees never uses.
PRELOAD = ("replay.tree_worker",)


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


__all__ = ["PRELOAD", "context", "start_fork_server"]
