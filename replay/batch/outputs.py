"""A batch's tables across drives: the results read as one, the summary, failures and drifts.

Every table is written under a temporary name and renamed, so a reader never sees half a file.
"""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import polars as pl

from replay.batch.task import PART_NAME, RESULTS_DIR, TMP_MARK, DriveOutcome, partition_dir, rrd_path

SUMMARY_KEYS = ("drive", "model", "distance_m")
ALL = "(all)"


def write_atomic(path: Path, write: Callable[[Path], Any]) -> Path:
    """``write(tmp)`` then rename to ``path``: the file is whole or absent."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def sweep_temporaries(out_dir: Path) -> list[Path]:
    """Remove the temporary files a killed or interrupted drive left under ``out_dir``."""
    left = [p for p in out_dir.rglob(f".*{TMP_MARK}*") if p.is_file()]
    for p in left:
        p.unlink(missing_ok=True)
    return left


def remove_outputs(out_dir: Path, name: str) -> None:
    """Remove a drive's partition and recording (a failed drive must show none from before)."""
    (partition_dir(out_dir, name) / PART_NAME).unlink(missing_ok=True)
    rrd_path(out_dir, name).unlink(missing_ok=True)


def read_results(out_dir: Path, names: Sequence[str] | None = None) -> pl.DataFrame:
    """The results of the drives ``names`` (default: every partition) as one table with a
    ``drive`` column (a string, even where names look like numbers or dates)."""
    root = out_dir / RESULTS_DIR
    if names is None:
        files = sorted(root.glob(f"drive=*/{PART_NAME}"))
    else:
        files = [partition_dir(out_dir, n) / PART_NAME for n in names]
        files = [f for f in files if f.exists()]
    if not files:
        return pl.DataFrame(schema={"drive": pl.String})
    return pl.scan_parquet(
        files, hive_partitioning=True, hive_schema={"drive": pl.String}, try_parse_hive_dates=False
    ).collect()


def _aggregate(table: pl.DataFrame, by: list[str]) -> pl.DataFrame:
    return table.group_by(by).agg(
        pl.struct("drive", "tree_id").n_unique().alias("trees"),
        pl.len().alias("rows"),
        pl.col("offtarget_pct").mean().alias("mean_offtarget_pct"),
        pl.col("error_uncorrected_m").mean().alias("mean_error_uncorrected_m"),
        pl.col("error_corrected_m").mean().alias("mean_error_corrected_m"),
    )


def summary_table(table: pl.DataFrame) -> pl.DataFrame:
    """Per drive and over all drives (``drive`` = "(all)"), per model, per distance and over all
    distances (``distance_m`` null): trees, rows, mean off-target %, mean errors (null: no truth)."""
    if table.height == 0:
        return pl.DataFrame(
            schema={
                "drive": pl.String,
                "model": pl.String,
                "distance_m": pl.Float64,
                "trees": pl.UInt32,
                "rows": pl.UInt32,
                "mean_offtarget_pct": pl.Float64,
                "mean_error_uncorrected_m": pl.Float64,
                "mean_error_corrected_m": pl.Float64,
            }
        )
    parts = [
        _aggregate(table, ["drive", "model", "distance_m"]),
        _aggregate(table, ["drive", "model"]).with_columns(pl.lit(None, pl.Float64).alias("distance_m")),
        _aggregate(table, ["model", "distance_m"]).with_columns(pl.lit(ALL).alias("drive")),
        _aggregate(table, ["model"]).with_columns(
            pl.lit(ALL).alias("drive"), pl.lit(None, pl.Float64).alias("distance_m")
        ),
    ]
    cols = ["drive", "model", "distance_m", "trees", "rows", "mean_offtarget_pct"]
    cols += ["mean_error_uncorrected_m", "mean_error_corrected_m"]
    out = pl.concat([p.select(cols) for p in parts], how="vertical_relaxed")
    return out.sort([pl.col("drive") == ALL, "drive", "model", pl.col("distance_m").is_null(), "distance_m"])


def summary_document(
    summary: pl.DataFrame, outcomes: Sequence[DriveOutcome], *, settings: dict[str, Any], interrupted: bool
) -> dict[str, Any]:
    """summary.json: the batch's counts and settings, and the summary table nested by drive,
    model and distance ("all" for every distance)."""
    nested: dict[str, Any] = {}
    for row in summary.iter_rows(named=True):
        d = "all" if row["distance_m"] is None else f"{row['distance_m']:.2f}"
        figures = {k: row[k] for k in summary.columns if k not in SUMMARY_KEYS}
        nested.setdefault(row["drive"], {}).setdefault(row["model"], {})[d] = figures
    done = [o for o in outcomes if o.ok]
    return {
        "drives": {
            "total": settings.get("drives_total", len(outcomes)),
            "replayed": len(done),
            "failed": len(outcomes) - len(done),
            "interrupted": interrupted,
        },
        "settings": settings,
        "per_drive": {
            o.name: {
                "rows": o.rows,
                "trees": o.trees,
                "scans": o.scans,
                "points": o.points,
                "seconds": o.seconds,
            }
            for o in done
        },
        "summary": nested,
    }


def failures_table(outcomes: Sequence[DriveOutcome]) -> pl.DataFrame:
    """One row per failed drive: name, file, the error line."""
    failed = [o for o in outcomes if not o.ok]
    return pl.DataFrame(
        {
            "drive": [o.name for o in failed],
            "path": [o.path for o in failed],
            "error": [o.error for o in failed],
        },
        schema={"drive": pl.String, "path": pl.String, "error": pl.String},
    )


def drift_table(outcomes: Sequence[DriveOutcome]) -> pl.DataFrame:
    """Every drift of every checked drive, one row each, named by its drive."""
    rows = []
    for o in outcomes:
        for d in o.drifts:
            tree, dist, model = d.key
            rows.append(
                {
                    "drive": o.name,
                    "tree_id": str(tree),
                    "distance_m": None if dist != dist else float(dist),
                    "model": str(model),
                    "column": d.column,
                    "golden": None if d.golden is None else str(d.golden),
                    "actual": None if d.actual is None else str(d.actual),
                    "tolerance": d.tolerance,
                }
            )
    schema = {
        "drive": pl.String,
        "tree_id": pl.String,
        "distance_m": pl.Float64,
        "model": pl.String,
        "column": pl.String,
        "golden": pl.String,
        "actual": pl.String,
        "tolerance": pl.Float64,
    }
    return pl.DataFrame(rows, schema=schema, orient="row")


def write_json(doc: dict[str, Any], path: Path) -> Path:
    return write_atomic(path, lambda tmp: tmp.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n"))
