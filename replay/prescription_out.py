"""The prescriptions file (``replay --prescription-out P.parquet``): one row per prescription and
section, written atomically with a CSV twin, and read back (for comparing live with offline)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from canopycorr.prescription import Prescription, SectionRate
from replay.errors import ReplayError
from replay.results import Column, read_table_file, write_results

_NS = 1_000_000_000
FloatArray = NDArray[np.float64]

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


@dataclass(frozen=True, eq=False)
class PrescriptionBlock:
    """Prescriptions as arrays, one row each (about 200 bytes a prescription, not a record and
    six section records): what a whole drive's prescriptions are held as until written."""

    row_start_m: FloatArray
    row_end_m: FloatArray
    distance_m: FloatArray
    model: NDArray[np.str_]
    t_arrive_s: FloatArray
    pose_time_s: FloatArray
    z_min_m: FloatArray  # (k,) the sections, shared by every row
    z_max_m: FloatArray
    rate_pct: FloatArray  # (n, k)
    density_pts_m2: FloatArray  # (n, k)
    true_density_pts_m2: FloatArray  # (n, k), NaN where there is no truth

    def __len__(self) -> int:
        return int(self.row_start_m.size)

    @classmethod
    def of(
        cls, prescriptions: Sequence[Prescription], true_density: FloatArray | None = None
    ) -> PrescriptionBlock:
        """The prescriptions (all with the same sections) as a block; ``true_density`` (n, k)."""
        first = prescriptions[0].sections if prescriptions else ()
        k = len(first)

        def col(name: str) -> FloatArray:
            return np.array([getattr(p, name) for p in prescriptions], dtype=np.float64)

        def sec(name: str) -> FloatArray:
            return np.array(
                [[getattr(s, name) for s in p.sections] for p in prescriptions], np.float64
            ).reshape(len(prescriptions), k)

        true = np.full((len(prescriptions), k), np.nan) if true_density is None else true_density
        return cls(
            col("row_start_m"),
            col("row_end_m"),
            col("distance_m"),
            np.array([p.model for p in prescriptions], dtype=str),
            col("t_arrive_s"),
            col("pose_time_s"),
            np.array([s.z_min_m for s in first]),
            np.array([s.z_max_m for s in first]),
            sec("rate_pct"),
            sec("density_pts_m2"),
            np.asarray(true, dtype=np.float64).reshape(len(prescriptions), k),
        )

    @classmethod
    def concat(cls, blocks: Sequence[PrescriptionBlock]) -> PrescriptionBlock:
        """One block of many (the sections of the first that holds rows)."""
        full = [b for b in blocks if len(b)] or list(blocks[:1]) or [cls.of([])]
        names = [f.name for f in fields(cls)]
        shared = {"z_min_m", "z_max_m"}
        parts = {n: np.concatenate([getattr(b, n) for b in full]) for n in names if n not in shared}
        return cls(**parts, z_min_m=full[0].z_min_m, z_max_m=full[0].z_max_m)

    def records(self) -> list[Prescription]:
        """The rows as :class:`Prescription` records."""
        out = []
        for i in range(len(self)):
            sections = tuple(
                SectionRate(float(lo), float(hi), float(r), float(d))
                for lo, hi, r, d in zip(
                    self.z_min_m, self.z_max_m, self.rate_pct[i], self.density_pts_m2[i], strict=True
                )
            )
            out.append(
                Prescription(
                    float(self.row_start_m[i]),
                    float(self.row_end_m[i]),
                    float(self.distance_m[i]),
                    str(self.model[i]),
                    float(self.t_arrive_s[i]),
                    float(self.pose_time_s[i]),
                    sections,
                )
            )
        return out

    def table(self) -> pl.DataFrame:
        """The long table: one row per (prescription, section), sorted by slice, distance, model."""
        n, k = self.rate_pct.shape if self.rate_pct.ndim == 2 else (0, 0)

        def rows(a: np.ndarray) -> np.ndarray:
            return np.repeat(a, k)

        true = self.true_density_pts_m2.ravel()
        cols: dict[str, Any] = {
            "row_start_m": rows(self.row_start_m),
            "row_end_m": rows(self.row_end_m),
            "distance_m": rows(self.distance_m),
            "model": rows(self.model).tolist(),
            "t_arrive_ns": rows(np.round(self.t_arrive_s * _NS).astype(np.int64)),
            "pose_time_ns": rows(np.round(self.pose_time_s * _NS).astype(np.int64)),
            "section": np.tile(np.arange(k, dtype=np.int64), n),
            "z_min_m": np.tile(self.z_min_m, n),
            "z_max_m": np.tile(self.z_max_m, n),
            "rate_pct": self.rate_pct.ravel(),
            "density_pts_m2": self.density_pts_m2.ravel(),
            "true_density_pts_m2": pl.Series(true, dtype=pl.Float64, nan_to_null=True),
        }
        return pl.DataFrame(cols, schema=_SCHEMA).sort(list(_KEYS))


def prescription_table(
    prescriptions: Sequence[Prescription],
    true_density: Mapping[tuple[float, float], np.ndarray] | None = None,
) -> pl.DataFrame:
    """The long table of ``prescriptions``: one row per (prescription, section), sorted by
    slice, distance, model; ``true_density`` maps (row_start_m, distance_m) to the true section
    densities."""
    truth = true_density or {}
    k = len(prescriptions[0].sections) if prescriptions else 0
    true = np.array(
        [truth.get((p.row_start_m, p.distance_m), np.full(k, np.nan)) for p in prescriptions], np.float64
    )
    return PrescriptionBlock.of(prescriptions, true if prescriptions else None).table()


def write_prescriptions(
    table: pl.DataFrame, path: str | Path, provenance: dict[str, Any] | None = None
) -> tuple[Path, Path]:
    """``P.parquet`` and ``P.csv`` beside it, both complete or neither (:mod:`recorder.atomic`);
    ``provenance`` goes into the parquet metadata as JSON under the key ``canopycorr``."""
    return write_results(table, path, provenance)


def read_prescriptions(path: str | Path) -> tuple[pl.DataFrame, dict[str, Any] | None]:
    """A prescriptions parquet file and its provenance record (None when it carries none)."""
    return read_table_file(path, PRESCRIPTION_COLUMNS, PrescriptionFileError, "prescriptions")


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
    "PrescriptionBlock",
    "PrescriptionFileError",
    "prescription_table",
    "prescriptions_of",
    "read_prescriptions",
    "write_prescriptions",
]
