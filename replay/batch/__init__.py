"""Fleet replays: a season of drives replayed (or checked against goldens) in one command.

Each drive is one task, run in a worker process of the standard library (``local``) or on a Ray
cluster (``ray``); every task calls the single-drive entry points (:func:`replay.run.replay_drive`,
:func:`replay.check.check_drive`), so a drive's rows are those of its single-drive replay. Nothing
heavy is imported here: the engines import what they need when they run.
"""
