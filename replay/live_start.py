"""The live correction ``record --correct ...`` asks for, from its options (checked here, one line
each): the engine in a thread (:mod:`replay.live_correct`) or in a process of its own
(:mod:`replay.live_process`)."""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

from canopycorr.correction import DEFAULT_MODEL
from recorder.sources.session import RecordConfig
from replay.config import ReplayConfig
from replay.errors import ReplayInputError
from replay.live_correct import ENGINE_PROCESS, ENGINE_THREAD, CorrectSettings, LiveCorrection
from replay.live_options import distances_of
from replay.live_process import LiveCorrectionProcess
from replay.prescription_options import prescription_config_from_args
from replay.prescription_sender import parse_target


def live_correction_from_args(args: argparse.Namespace, record: RecordConfig) -> Any:
    """The correction ``record --correct ...`` asks for (options checked here, one line each):
    a :class:`~replay.live_process.LiveCorrectionProcess` or, with ``--correct-engine thread``,
    a :class:`LiveCorrection`."""
    if not getattr(args, "correct", False):
        raise ReplayInputError("the live correction needs --correct")
    target = getattr(args, "prescription", None)
    if target is not None:
        parse_target(target)
    model = getattr(args, "model", DEFAULT_MODEL)
    config = prescription_config_from_args(args, distances_m=distances_of(args), models=[model])
    ReplayConfig(distances_m=config.distances_m)  # the replay's own distance checks (one line each)
    engine = getattr(args, "correct_engine", ENGINE_PROCESS)
    settings = CorrectSettings(replace(config, models=(model,)), model, target, engine)
    if engine == ENGINE_THREAD:
        return LiveCorrection(settings, record)
    return LiveCorrectionProcess(settings, record)


__all__ = ["live_correction_from_args"]
