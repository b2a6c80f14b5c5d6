"""A command's start-up imports, made with the garbage collector paused and then frozen.

A replay's processes import numpy, scipy, Rerun, polars, the readers and the pipeline first: some
100,000 objects that live as long as the process. Collecting while they are made frees nothing
(about 0.08 s of CPU a process), and every full collection after would scan them all again (about
0.05 s each). :func:`imports_frozen` pauses the collector for such a block of imports, then moves
what exists into the permanent generation (``gc.freeze``), which collections skip. In a server that
forks (the replay's fork server, :mod:`replay.worker_imports`) this is the pattern Python documents:
the children's collections do not touch, and so do not copy, the pages of what they inherited.
"""

from __future__ import annotations

import atexit
import contextlib
import gc
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def imports_frozen() -> Iterator[None]:
    """Run a block of start-up imports with the collector paused, then freeze what exists.

    Only when the block imported a module: a process that runs the block again (a batch worker
    replays drive after drive) finds its modules loaded, and freezing then would only keep what
    the earlier drives left for the collector alive for good."""
    modules = len(sys.modules)
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if len(sys.modules) > modules:
            gc.freeze()
        if enabled:
            gc.enable()


# What is frozen goes back to the collector at exit, so that an interpreter that shuts down the
# normal way still frees it: extension modules check at shutdown that their objects were freed
# (nanobind's "leaked instances" warnings otherwise). A no-op when nothing is frozen.
atexit.register(gc.unfreeze)


__all__ = ["imports_frozen"]
