"""Replay a recorded drive: MCAP in, corrected canopies to Rerun, results tables, golden checks.

Modules: :mod:`replay.source` (the drive opened once, the protocol the engine reads through),
:mod:`replay.reader` (the streaming readers: :mod:`replay.lidar`, :mod:`replay.ins`,
:mod:`replay.truth_stream`, :mod:`replay.drive_info`), :mod:`replay.engine` (the replay loop),
:mod:`replay.config`, :mod:`replay.band` (band cut, tree finding), :mod:`replay.tree_stage` (the
per-tree stage), :mod:`replay.tree_worker` (the worker pool for it), :mod:`replay.truth` and
:mod:`replay.truth_window` (scoring against a simulated drive's truth), :mod:`replay.rerun_log`,
:mod:`replay.results`, :mod:`replay.check`, :mod:`replay.run` and :mod:`replay.cli`.
"""
