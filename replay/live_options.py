"""``record``'s live-correction options: ``--correct``, ``--model``, ``--distances``, ``--prescription``
and the prescription's shared ones (:mod:`replay.prescription_options`).

Mounted into the recorder's ``record`` parser by the ``canopycorr`` command (:mod:`replay.cli`),
since the recorder may not import the replay. Building them imports nothing heavy.
"""

from __future__ import annotations

import argparse
import itertools

from replay.options import DEFAULT_MODEL_HELP, parse_distances
from replay.prescription_options import add_prescription_options

#: ``"none"`` (canopycorr.prescription.MODEL_NONE) and canopycorr.correction.MODEL_NAMES (tested).
LIVE_MODELS = ("none", "paper", "so3", "rigid")
DEFAULT_LIVE_DISTANCES_M = (2.44,)


def add_correct_options(parser: argparse.ArgumentParser) -> None:
    """The live correction's options on ``record``."""
    g = parser.add_argument_group("live correction (record --correct)")
    g.add_argument(
        "--correct",
        action="store_true",
        help="correct and prescribe live: spray rates per slice and nozzle section, just in time",
    )
    g.add_argument(
        "--model",
        choices=LIVE_MODELS,
        default=DEFAULT_MODEL_HELP,
        help="correction model of the prescriptions (none: the nozzle passes where the sensor was)",
    )
    g.add_argument(
        "--distances",
        type=parse_distances,
        nargs="+",
        default=[DEFAULT_LIVE_DISTANCES_M],
        metavar="M",
        help="sensor-to-nozzle distances, metres, each in (0, 20]; several: 2.44 4.88 or 2.44,4.88 "
        "(default 2.44)",
    )
    g.add_argument(
        "--prescription",
        default=None,
        metavar="udp://HOST:PORT",
        help="send each prescription as one JSON datagram here (always written to /prescription)",
    )
    g.add_argument(
        "--correct-engine",
        choices=("process", "thread"),
        default="process",
        help="where the live engine runs: a process of its own, or a thread of the recorder's",
    )
    add_prescription_options(g)


def distances_of(args: argparse.Namespace) -> tuple[float, ...]:
    """The ``--distances`` given, flattened (each word may list several, comma-separated)."""
    return tuple(itertools.chain.from_iterable(getattr(args, "distances", [DEFAULT_LIVE_DISTANCES_M])))


__all__ = ["DEFAULT_LIVE_DISTANCES_M", "LIVE_MODELS", "add_correct_options", "distances_of"]
