"""The worker processes' imports, made once in the fork server and frozen: what it preloads
(:data:`replay.process_context.PRELOAD`), under :func:`recorder.startup.imports_frozen`, so that
neither the server nor the workers forked from it collect (and copy) what they import."""

from __future__ import annotations

from recorder.startup import imports_frozen

with imports_frozen():
    import replay.decode_worker  # the decoding process's modules
    import replay.tree_worker  # noqa: F401  (the tree workers')
