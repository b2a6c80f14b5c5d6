"""Replay a recorded drive: MCAP in, corrected canopies to Rerun, results tables, golden checks.

Modules: :mod:`replay.reader` (streaming MCAP reader), :mod:`replay.engine` (the replay loop and
per-tree processing), :mod:`replay.tree_worker` (the worker pool for the per-tree stages),
:mod:`replay.truth` and :mod:`replay.truth_window` (scoring against a simulated drive's truth),
:mod:`replay.rerun_log`, :mod:`replay.results`, :mod:`replay.check`, :mod:`replay.run` and
:mod:`replay.cli`.
"""
