"""The prescriptions file (``replay --prescription-out P.parquet``): one row per prescription and
section, written atomically with a CSV twin, and read back (for comparing live with offline)."""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from canopycorr.prescription import Prescription, SectionRate
from replay.errors import ReplayError
from replay.results import METADATA_KEY, Column, write_results

_NS = 1_000_000_000

#: The prescriptions table, in column order (docs/prescription.md lists the same).
PRESCRIPTION_TABLE: tuple[Column, ...] = (
    Column("row_start_m", pl.Float64, "m", "slice start along the track (the drive's along-row coordinate)"),
    Column("row_end_m", pl.Float64, "m", "slice end along the track"),
    Column("distance_m", pl.Float64, "m", "sensor-to-nozzle distance"),
    Column("model", pl.Utf8, "", "none (no correction) or the correction model: paper, so3, rigid"),
    Column("t_arrive_ns", pl.Int64, "ns", "nozzle arrival at row_start_m, device (INS) time, UTC epoch"),
    Column("pose_time_ns", pl.Int64, "ns", "device time of the newest INS sample the pose came from"),
    Column("section", pl.Int64, "", "section index, from 0 at the bottom"),
    Column("z_min_m", pl.Float64, "m", "section bottom above the ground"),
    Column("z_max_m", pl.Float64, "m", "section top above the ground"),
    Column("rate_pct", pl.Float64, "%", "spray rate; 0: no spray"),
    Column("density_pts_m2", pl.Float64, "1/m2", "canopy points per m2 of the section-slice face"),
    Column(
        "true_density_pts_m2",
        pl.Float64,
        "1/m2",
        "simulated drives: the same points' density in the true nozzle frame at the true arrival",
    ),
)
PRESCRIPTION_COLUMNS = tuple(c.name for c in PRESCRIPTION_TABLE)
_SCHEMA: dict[str, Any] = {c.name: c.dtype for c in PRESCRIPTION_TABLE}
_KEYS = ("row_start_m", "distance_m", "model", "section")


class PrescriptionFileError(ReplayError):
    """A prescriptions file that cannot be read; the message names it."""


def prescription_table(
    prescriptions: Iterable[Prescription],
    true_density: Mapping[tuple[float, float], np.ndarray] | None = None,
) -> pl.DataFrame:
    """The long table: one row per (prescription, section), sorted by slice, distance, model.

    ``true_density`` maps (row_start_m, distance_m) to the true section densities.
    """
    cols: dict[str, list[Any]] = {c: [] for c in PRESCRIPTION_COLUMNS}
    truth = true_density or {}
    for p in prescriptions:
        true = truth.get((p.row_start_m, p.distance_m))
        for k, s in enumerate(p.sections):
            cols["row_start_m"].append(p.row_start_m)
            cols["row_end_m"].append(p.row_end_m)
            cols["distance_m"].append(p.distance_m)
            cols["model"].append(p.model)
            cols["t_arrive_ns"].append(round(p.t_arrive_s * _NS))
            cols["pose_time_ns"].append(round(p.pose_time_s * _NS))
            cols["section"].append(k)
            cols["z_min_m"].append(s.z_min_m)
            cols["z_max_m"].append(s.z_max_m)
            cols["rate_pct"].append(s.rate_pct)
            cols["density_pts_m2"].append(s.density_pts_m2)
            cols["true_density_pts_m2"].append(None if true is None else float(true[k]))
    return pl.DataFrame(cols, schema=_SCHEMA).sort(list(_KEYS))


def write_prescriptions(
    table: pl.DataFrame, path: str | Path, provenance: dict[str, Any] | None = None
) -> tuple[Path, Path]:
    """``P.parquet`` and ``P.csv`` beside it, both complete or neither (:mod:`recorder.atomic`);
    ``provenance`` goes into the parquet metadata as JSON under the key ``canopycorr``."""
    return write_results(table, path, provenance)


def read_prescriptions(path: str | Path) -> tuple[pl.DataFrame, dict[str, Any] | None]:
    """A prescriptions parquet file and its provenance record (None when it carries none)."""
    import pyarrow.parquet as pq

    p = Path(path)
    try:
        table = pl.read_parquet(p)
        meta = pq.read_metadata(p).metadata or {}
    except (OSError, pl.exceptions.PolarsError) as exc:
        raise PrescriptionFileError(f"{p}: not a readable prescriptions file ({exc})") from None
    missing = [c for c in PRESCRIPTION_COLUMNS if c not in table.columns]
    if missing:
        raise PrescriptionFileError(f"{p}: not a prescriptions table (no column {', '.join(missing)})")
    raw = meta.get(METADATA_KEY.encode())
    try:
        record = None if raw is None else json.loads(raw)
    except json.JSONDecodeError as exc:
        raise PrescriptionFileError(f"{p}: metadata key {METADATA_KEY!r} is not JSON ({exc.msg})") from None
    return table, record


def prescriptions_of(table: pl.DataFrame) -> list[Prescription]:
    """The table's rows grouped back into :class:`Prescription` records (sections in order)."""
    out: list[Prescription] = []
    keys = ["row_start_m", "distance_m", "model"]
    for (start, dist, model), group in table.sort([*keys, "section"]).group_by(keys, maintain_order=True):
        first = group.row(0, named=True)
        sections = tuple(
            SectionRate(r["z_min_m"], r["z_max_m"], r["rate_pct"], r["density_pts_m2"])
            for r in group.iter_rows(named=True)
        )
        out.append(
            Prescription(
                row_start_m=float(start),
                row_end_m=float(first["row_end_m"]),
                distance_m=float(dist),
                model=str(model),
                t_arrive_s=first["t_arrive_ns"] / _NS,
                pose_time_s=first["pose_time_ns"] / _NS,
                sections=sections,
            )
        )
    return out


__all__ = [
    "PRESCRIPTION_COLUMNS",
    "PRESCRIPTION_TABLE",
    "PrescriptionFileError",
    "prescription_table",
    "prescriptions_of",
    "read_prescriptions",
    "write_prescriptions",
]
