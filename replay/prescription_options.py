"""The prescription's command-line options, shared by ``replay --prescription-out`` and
``record --correct``.

Building them imports nothing heavy: the library's defaults are written out here as text and
tested equal to :mod:`canopycorr.prescription`'s; :func:`prescription_config_from_args` turns the
parsed options into a :class:`replay.prescribe.PrescriptionConfig`.
"""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Sequence
from typing import Any

#: ``canopycorr.prescription.DEFAULT_SLICE_M`` (m), named without importing the library (tested).
DEFAULT_SLICE_HELP_M = 0.25
#: The edges of ``canopycorr.prescription.DEFAULT_SECTIONS`` (m above ground), tested equal.
DEFAULT_SECTIONS_HELP = "0.5,1,1.5,2,2.5,3,3.5"
#: ``canopycorr.prescription.DEFAULT_RATE_TABLE`` as density:rate pairs, tested equal.
DEFAULT_RATE_TABLE_HELP = "1000:30,5000:60,10000:100"
#: ``canopycorr.prescription.DEFAULT_LEAD_S`` in ms, tested equal.
DEFAULT_LEAD_HELP_MS = 100.0


def parse_sections(text: str) -> tuple[float, ...]:
    """``0.5,1,1.5`` -> section edges (m above ground), two or more, strictly increasing."""
    try:
        edges = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--sections must be comma-separated heights in m, got {text!r}"
        ) from None
    if len(edges) < 2 or any(b <= a for a, b in itertools.pairwise(edges)):
        raise argparse.ArgumentTypeError(
            f"--sections must be two or more strictly increasing heights in m, got {text!r}"
        )
    return edges


def parse_rate_table(text: str) -> tuple[tuple[float, float], ...]:
    """``20:30,80:60`` -> (density points/m^2, rate %) pairs."""
    pairs = []
    for item in (v.strip() for v in text.split(",")):
        if not item:
            continue
        density, sep, rate = item.partition(":")
        try:
            if not sep:
                raise ValueError(item)
            pairs.append((float(density), float(rate)))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"--rate-table must be density:rate pairs (points/m2:%), e.g. {DEFAULT_RATE_TABLE_HELP}, "
                f"got {text!r}"
            ) from None
    if not pairs:
        raise argparse.ArgumentTypeError(f"--rate-table holds no density:rate pair: {text!r}")
    return tuple(pairs)


def add_prescription_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--slice``, ``--sections``, ``--rate-table`` and ``--lead-ms`` (None when not given)."""
    parser.add_argument(
        "--slice",
        type=float,
        default=None,
        metavar="M",
        help=f"prescription slice length along the row, metres (default {DEFAULT_SLICE_HELP_M:g})",
    )
    parser.add_argument(
        "--sections",
        type=parse_sections,
        default=None,
        metavar="Z,Z,...",
        help="nozzle section edges, metres above ground, ascending: consecutive pairs are the "
        f"sections (default {DEFAULT_SECTIONS_HELP}: six of 0.5 m)",
    )
    parser.add_argument(
        "--rate-table",
        type=parse_rate_table,
        default=None,
        metavar="D:R,...",
        help="canopy density (points per m2 of section-slice face) : spray rate (%%) pairs, "
        f"densities ascending; below the first no spray (default {DEFAULT_RATE_TABLE_HELP})",
    )
    parser.add_argument(
        "--lead-ms",
        type=float,
        default=None,
        metavar="MS",
        help=f"a prescription is due this long before its nozzle arrives, milliseconds "
        f"(default {DEFAULT_LEAD_HELP_MS:g})",
    )


def prescription_config_from_args(
    args: argparse.Namespace,
    *,
    distances_m: Sequence[float],
    models: Sequence[str],
    mount_height_m: float | None = None,
) -> Any:
    """A :class:`~replay.prescribe.PrescriptionConfig` from the options; ``models`` are the
    correction models asked for, ``"none"`` (no correction) is always added first;
    ``mount_height_m`` is base_link's height above the ground (default: the library's)."""
    from canopycorr.errors import ConfigError
    from canopycorr.prescription import (
        DEFAULT_LEAD_S,
        DEFAULT_RATE_TABLE,
        DEFAULT_SECTIONS,
        DEFAULT_SLICE_M,
        MODEL_NONE,
        RateTable,
        sections_from_edges,
    )
    from replay.errors import ReplayInputError
    from replay.prescribe import DEFAULT_MOUNT_HEIGHT_M, PrescriptionConfig

    slice_m = getattr(args, "slice", None)
    edges = getattr(args, "sections", None)
    pairs = getattr(args, "rate_table", None)
    lead_ms = getattr(args, "lead_ms", None)
    try:
        sections = DEFAULT_SECTIONS if edges is None else sections_from_edges(edges)
    except ConfigError as exc:
        raise ReplayInputError(f"--sections: {exc}") from None
    try:
        table = DEFAULT_RATE_TABLE if pairs is None else RateTable(*map(tuple, zip(*pairs, strict=True)))
    except ConfigError as exc:
        raise ReplayInputError(f"--rate-table: {exc}") from None
    names = (MODEL_NONE, *(m for m in models if m != MODEL_NONE))
    return PrescriptionConfig(
        slice_m=DEFAULT_SLICE_M if slice_m is None else float(slice_m),
        sections=sections,
        table=table,
        distances_m=tuple(float(d) for d in distances_m),
        models=names,
        lead_s=DEFAULT_LEAD_S if lead_ms is None else float(lead_ms) / 1000.0,
        mount_height_m=DEFAULT_MOUNT_HEIGHT_M if mount_height_m is None else float(mount_height_m),
    )


__all__ = [
    "DEFAULT_LEAD_HELP_MS",
    "DEFAULT_RATE_TABLE_HELP",
    "DEFAULT_SECTIONS_HELP",
    "DEFAULT_SLICE_HELP_M",
    "add_prescription_options",
    "parse_rate_table",
    "parse_sections",
    "prescription_config_from_args",
]
