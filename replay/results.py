"""The results table (one row per tree x distance x model), its files and the per-model summary."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from canopycorr.geodesy import LocalTangentPlane
from recorder.atomic import OutputError, atomic_outputs, write_text
from replay.engine import TreeOutcome
from replay.errors import ReplayError


@dataclass(frozen=True)
class Column:
    """One column of the results table: its name, type, unit and meaning (docs/results.md)."""

    name: str
    dtype: Any
    unit: str
    meaning: str


_UTC = pl.Datetime("ns", "UTC")

#: The results table, in column order: the one definition (docs/results.md lists the same).
TABLE: tuple[Column, ...] = (
    Column("tree_id", pl.Int64, "", "tree number along the drive, from 0"),
    Column("t_ref", _UTC, "UTC", "reference time: the middle of the tree's reference scan"),
    Column(
        "t_spray", _UTC, "UTC", "spraying time: the vehicle has travelled distance_m further along the track"
    ),
    Column("distance_m", pl.Float64, "m", "sensor-to-nozzle distance"),
    Column("model", pl.Utf8, "", "correction model: paper, so3 or rigid"),
    Column("tree_row_m", pl.Float64, "m", "tree centre along the track from the drive's start"),
    Column("tree_east_m", pl.Float64, "m", "canopy centroid, east of the drive's ENU origin"),
    Column("tree_north_m", pl.Float64, "m", "canopy centroid, north of the drive's ENU origin"),
    Column("tree_lat_deg", pl.Float64, "deg", "canopy centroid, WGS-84 latitude"),
    Column("tree_lon_deg", pl.Float64, "deg", "canopy centroid, WGS-84 longitude"),
    Column("roll_ref_deg", pl.Float64, "deg", "INS roll at t_ref (positive right side down)"),
    Column("pitch_ref_deg", pl.Float64, "deg", "INS pitch at t_ref (positive nose up)"),
    Column("yaw_ref_deg", pl.Float64, "deg", "INS heading at t_ref (clockwise from true north)"),
    Column("roll_spray_deg", pl.Float64, "deg", "INS roll at t_spray"),
    Column("pitch_spray_deg", pl.Float64, "deg", "INS pitch at t_spray"),
    Column("yaw_spray_deg", pl.Float64, "deg", "INS heading at t_spray"),
    Column("d_roll_deg", pl.Float64, "deg", "roll change, spray minus reference"),
    Column("d_pitch_deg", pl.Float64, "deg", "pitch change, spray minus reference"),
    Column("d_yaw_deg", pl.Float64, "deg", "heading change, spray minus reference, wrapped to +-180"),
    Column(
        "mean_abs_dx_m", pl.Float64, "m", "mean |change| of the canopy points in x (forward) by the model"
    ),
    Column("mean_abs_dy_m", pl.Float64, "m", "mean |change| in y (left)"),
    Column("mean_abs_dz_m", pl.Float64, "m", "mean |change| in z (up)"),
    Column("n_points", pl.Int64, "", "canopy points (ROI crop minus ground)"),
    Column("n_points_frame", pl.Int64, "", "points of the tree's reference scan"),
    Column("area_scanned_m2", pl.Float64, "m2", "area of the scanned outline (x-z)"),
    Column("area_corrected_m2", pl.Float64, "m2", "area of the model's predicted outline"),
    Column("area_intersection_m2", pl.Float64, "m2", "area of their intersection"),
    Column(
        "offtarget_pct",
        pl.Float64,
        "%",
        "the study's figure: share of the scanned outline the predicted outline does not cover",
    ),
    Column(
        "offtarget_uncorrected_pct",
        pl.Float64,
        "%",
        "simulated drives: share of the scanned outline where the true canopy no longer is",
    ),
    Column(
        "offtarget_residual_pct",
        pl.Float64,
        "%",
        "simulated drives: share of the predicted outline where the true canopy is not",
    ),
    Column(
        "error_uncorrected_m",
        pl.Float64,
        "m",
        "simulated drives: mean distance, scanned to true canopy points",
    ),
    Column(
        "error_corrected_m",
        pl.Float64,
        "m",
        "simulated drives: mean distance, predicted to true canopy points",
    ),
)
#: Column order of the results table; the golden check compares these.
COLUMNS = tuple(c.name for c in TABLE)
KEY_COLUMNS = ("tree_id", "distance_m", "model")
TIME_COLUMNS = tuple(c.name for c in TABLE if c.dtype == _UTC)
_SCHEMA: dict[str, Any] = {c.name: c.dtype for c in TABLE}
_NS = 1_000_000_000
#: Parquet file metadata key holding the provenance record (replay.settings) as JSON.
METADATA_KEY = "canopycorr"
CSV_DATETIME_FORMAT = "%Y-%m-%dT%H:%M:%S%.9fZ"


class ResultsFileError(ReplayError):
    """A results file that cannot be read back (not parquet, or not a results table)."""


def _nan3(v: tuple[float, float, float] | None) -> tuple[float, float, float]:
    return (math.nan, math.nan, math.nan) if v is None else v


def results_table(outcomes: Sequence[TreeOutcome], origin: LocalTangentPlane | None = None) -> pl.DataFrame:
    """The outcomes as a polars table, sorted by tree, model, distance.

    ``origin`` is the drive's ENU origin (the INS timeline's): without it latitude and longitude
    are null.
    """
    rows = []
    for o in outcomes:
        r = o.result
        att_ref, att_spray = r.attitude_ref, r.attitude_spray
        east, north, up = _nan3(r.position_world)
        rows.append(
            {
                "tree_id": r.tree_id,
                "t_ref": round(r.t_ref_s * _NS),
                "t_spray": round(r.t_spray_s * _NS),
                "distance_m": r.distance_m,
                "model": r.model,
                "tree_row_m": o.row_m,
                "tree_east_m": east,
                "tree_north_m": north,
                "tree_up": up,
                "roll_ref_deg": att_ref[0],
                "pitch_ref_deg": att_ref[1],
                "yaw_ref_deg": att_ref[2],
                "roll_spray_deg": att_spray[0],
                "pitch_spray_deg": att_spray[1],
                "yaw_spray_deg": att_spray[2],
                "d_roll_deg": r.d_roll_deg,
                "d_pitch_deg": r.d_pitch_deg,
                "d_yaw_deg": r.d_yaw_deg,
                "mean_abs_dx_m": r.mean_abs_change_m[0],
                "mean_abs_dy_m": r.mean_abs_change_m[1],
                "mean_abs_dz_m": r.mean_abs_change_m[2],
                "n_points": r.n_points_canopy,
                "n_points_frame": r.n_points_frame,
                "area_scanned_m2": r.area_scanned_m2,
                "area_corrected_m2": r.area_corrected_m2,
                "area_intersection_m2": r.area_intersection_m2,
                "offtarget_pct": r.offtarget_pct,
                "offtarget_uncorrected_pct": o.offtarget_uncorrected_pct,
                "offtarget_residual_pct": o.offtarget_residual_pct,
                "error_uncorrected_m": o.error_uncorrected_m,
                "error_corrected_m": o.error_corrected_m,
            }
        )
    if not rows:
        return pl.DataFrame(schema=_SCHEMA)
    lat = lon = [None] * len(rows)
    if origin is not None:
        enu = np.array([[row[k] for k in ("tree_east_m", "tree_north_m", "tree_up")] for row in rows], float)
        lat_a, lon_a, _ = origin.to_lla(enu)
        lat, lon = lat_a.tolist(), lon_a.tolist()
    for row, la, lo in zip(rows, lat, lon, strict=True):
        del row["tree_up"]
        row["tree_lat_deg"], row["tree_lon_deg"] = la, lo
    raw = {**_SCHEMA, **{c: pl.Int64 for c in TIME_COLUMNS}}
    table = pl.DataFrame(rows, schema=raw, orient="row").with_columns(
        pl.col(c).cast(_UTC) for c in TIME_COLUMNS
    )
    return table.select(COLUMNS).sort(["tree_id", "model", "distance_m"])


def epoch_seconds(table: pl.DataFrame) -> pl.DataFrame:
    """The table with its datetime columns as float UTC epoch seconds (golden files, JSON);
    columns already in seconds are left as they are."""
    times = [c for c in TIME_COLUMNS if c in table.columns and isinstance(table.schema[c], pl.Datetime)]
    return table.with_columns((pl.col(c).dt.epoch("ns").cast(pl.Float64) / _NS).alias(c) for c in times)


def write_results(
    table: pl.DataFrame, parquet_path: str | Path, provenance: dict[str, Any] | None = None
) -> tuple[Path, Path]:
    """Write ``X.parquet`` and the same table as ``X.csv`` beside it (times ISO 8601 UTC).

    ``provenance`` (:func:`replay.settings.provenance`) goes into the parquet file's metadata
    as JSON under the key ``canopycorr``; the CSV stays a plain table.
    """
    pq = Path(parquet_path)
    csv = pq.with_suffix(".csv")
    meta = None if provenance is None else {METADATA_KEY: json.dumps(provenance, sort_keys=True)}
    # both complete, or neither: temporary names renamed together (recorder.atomic)
    with atomic_outputs(pq, csv, make_parents=True) as (tmp_pq, tmp_csv):
        _written(lambda: table.write_parquet(tmp_pq, metadata=meta), pq)
        _written(lambda: table.write_csv(tmp_csv, datetime_format=CSV_DATETIME_FORMAT), csv)
    return pq, csv


def _written(write: Callable[[], object], target: Path) -> None:
    """Run one writer; its failure (a full disk, an I/O error) as one line naming ``target``."""
    try:
        write()
    except (OSError, pl.exceptions.PolarsError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise OutputError(f"{target}: {reason.strip().splitlines()[0] if reason.strip() else exc}") from None


def read_results(path: str | Path) -> tuple[pl.DataFrame, dict[str, Any] | None]:
    """A results parquet file and its provenance record (None when it carries none)."""
    return read_table_file(path, KEY_COLUMNS, ResultsFileError, "results")


def read_table_file(
    path: str | Path, required: Sequence[str], error: type[ReplayError], kind: str
) -> tuple[pl.DataFrame, dict[str, Any] | None]:
    """A parquet table holding ``required`` columns and its provenance record; ``error`` names
    the file as not a readable ``kind`` file, or not a ``kind`` table."""
    import pyarrow.parquet as pq

    p = Path(path)
    try:
        table = pl.read_parquet(p)
        meta = pq.read_metadata(p).metadata or {}
    except (OSError, pl.exceptions.PolarsError) as exc:
        raise error(f"{p}: not a readable {kind} file ({exc})") from None
    missing = [c for c in required if c not in table.columns]
    if missing:
        raise error(f"{p}: not a {kind} table (no column {', '.join(missing)})")
    raw = meta.get(METADATA_KEY.encode())
    try:
        record = None if raw is None else json.loads(raw)
    except json.JSONDecodeError as exc:
        raise error(f"{p}: metadata key {METADATA_KEY!r} is not JSON ({exc.msg})") from None
    return table, record


def summarize(table: pl.DataFrame) -> dict[str, Any]:
    """Per-model (and per model x distance) aggregates: trees, off-target, errors against the truth."""

    def agg(df: pl.DataFrame) -> dict[str, Any]:
        def mean(col: str) -> float | None:
            values = df[col].drop_nulls().drop_nans()
            return None if values.len() == 0 else float(values.mean())  # type: ignore[arg-type]

        unc, cor = mean("error_uncorrected_m"), mean("error_corrected_m")
        return {
            "rows": df.height,
            "trees": df["tree_id"].n_unique(),
            "mean_offtarget_pct": mean("offtarget_pct"),
            "max_offtarget_pct": None if df.height == 0 else float(df["offtarget_pct"].max()),  # type: ignore[arg-type]
            "mean_offtarget_uncorrected_pct": mean("offtarget_uncorrected_pct"),
            "mean_offtarget_residual_pct": mean("offtarget_residual_pct"),
            "mean_abs_dz_m": mean("mean_abs_dz_m"),
            "mean_error_uncorrected_m": unc,
            "mean_error_corrected_m": cor,
            "error_reduction": None if unc is None or cor is None or cor == 0 else unc / cor,
        }

    models: dict[str, Any] = {}
    for model in sorted(table["model"].unique().to_list()):
        sub = table.filter(pl.col("model") == model)
        entry = agg(sub)
        entry["by_distance"] = {
            f"{d:.2f}": agg(sub.filter(pl.col("distance_m") == d))
            for d in sorted(sub["distance_m"].unique().to_list())
        }
        models[model] = entry
    return {"trees": table["tree_id"].n_unique() if table.height else 0, "models": models}


def headline(summary: dict[str, Any]) -> list[str]:
    """Per model and distance: "uncorrected X % -> residual Y %" off target against the truth
    (simulated drives), else the study's off-target figure."""
    lines = []
    for model, entry in summary["models"].items():
        for d, agg in [("all", entry), *entry["by_distance"].items()]:
            unc, res = agg["mean_offtarget_uncorrected_pct"], agg["mean_offtarget_residual_pct"]
            where = "all distances" if d == "all" else f"{d} m"
            if unc is not None and res is not None:
                lines.append(
                    f"{model:>6} {where:>13}: off target uncorrected {unc:.1f} % -> residual {res:.1f} %"
                    f" (error {agg['mean_error_uncorrected_m']:.3f} -> {agg['mean_error_corrected_m']:.3f} m)"
                )
            else:
                lines.append(
                    f"{model:>6} {where:>13}: offtarget_pct {agg['mean_offtarget_pct']:.1f} % (no truth)"
                )
    return lines


def write_summary(summary: dict[str, Any], path: str | Path) -> Path:
    """The summary as JSON, complete or not at all (:mod:`recorder.atomic`)."""
    out = Path(path)
    return write_text(out, json.dumps(summary, indent=2, sort_keys=True) + "\n")


def markdown_table(table: pl.DataFrame, max_rows: int = 200) -> str:
    """The table as GitHub markdown (for the Rerun results document)."""
    cols = [
        "tree_id",
        "t_ref",
        "tree_row_m",
        "distance_m",
        "model",
        "roll_ref_deg",
        "pitch_ref_deg",
        "d_roll_deg",
        "d_pitch_deg",
        "d_yaw_deg",
        "n_points",
        "offtarget_pct",
        "offtarget_uncorrected_pct",
        "offtarget_residual_pct",
        "error_uncorrected_m",
        "error_corrected_m",
    ]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in table.head(max_rows).iter_rows(named=True):
        cells = []
        for c in cols:
            v = row[c]
            if hasattr(v, "strftime"):
                v = v.strftime("%H:%M:%S.%f")[:-3]
            cells.append("" if v is None else f"{v:.3f}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    if table.height > max_rows:
        lines.append(f"\n{table.height - max_rows} more rows in the results file.")
    return "\n".join(lines)
