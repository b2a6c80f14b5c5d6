"""The results table (one row per tree x distance x model), its files and the per-model summary."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import polars as pl

from recorder.atomic import OutputError, atomic_outputs, write_text
from replay.engine import TreeOutcome

#: Column order of the results table; the golden check compares these.
COLUMNS = (
    "tree_id",
    "t_ref",
    "distance_m",
    "model",
    "d_roll_deg",
    "d_pitch_deg",
    "d_yaw_deg",
    "mean_abs_dx_m",
    "mean_abs_dy_m",
    "mean_abs_dz_m",
    "n_points",
    "n_points_frame",
    "area_scanned_m2",
    "area_corrected_m2",
    "area_intersection_m2",
    "offtarget_pct",
    "error_uncorrected_m",
    "error_corrected_m",
)
KEY_COLUMNS = ("tree_id", "distance_m", "model")

_SCHEMA: dict[str, Any] = {
    "tree_id": pl.Int64,
    "t_ref": pl.Float64,
    "distance_m": pl.Float64,
    "model": pl.Utf8,
    "d_roll_deg": pl.Float64,
    "d_pitch_deg": pl.Float64,
    "d_yaw_deg": pl.Float64,
    "mean_abs_dx_m": pl.Float64,
    "mean_abs_dy_m": pl.Float64,
    "mean_abs_dz_m": pl.Float64,
    "n_points": pl.Int64,
    "n_points_frame": pl.Int64,
    "area_scanned_m2": pl.Float64,
    "area_corrected_m2": pl.Float64,
    "area_intersection_m2": pl.Float64,
    "offtarget_pct": pl.Float64,
    "error_uncorrected_m": pl.Float64,
    "error_corrected_m": pl.Float64,
}


def results_table(outcomes: Sequence[TreeOutcome]) -> pl.DataFrame:
    """The outcomes as a polars table, sorted by tree, model, distance. ``t_ref`` is UTC seconds."""
    rows = []
    for o in outcomes:
        r = o.result
        rows.append(
            {
                "tree_id": r.tree_id,
                "t_ref": r.t_ref_s,
                "distance_m": r.distance_m,
                "model": r.model,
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
                "error_uncorrected_m": o.error_uncorrected_m,
                "error_corrected_m": o.error_corrected_m,
            }
        )
    table = pl.DataFrame(rows, schema=_SCHEMA, orient="row") if rows else pl.DataFrame(schema=_SCHEMA)
    return table.sort(["tree_id", "model", "distance_m"])


def _written(write: Callable[[], object], target: Path) -> None:
    """Run one writer; its failure (a full disk, an I/O error) as one line naming ``target``."""
    try:
        write()
    except (OSError, pl.exceptions.PolarsError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise OutputError(f"{target}: {reason.strip().splitlines()[0] if reason.strip() else exc}") from None


def write_results(table: pl.DataFrame, parquet_path: str | Path) -> tuple[Path, Path]:
    """Write ``X.parquet`` and the same table as ``X.csv`` beside it: both complete, or neither
    (temporary names renamed together, :mod:`recorder.atomic`)."""
    pq = Path(parquet_path)
    csv = pq.with_suffix(".csv")
    with atomic_outputs(pq, csv, make_parents=True) as (tmp_pq, tmp_csv):
        _written(lambda: table.write_parquet(tmp_pq), pq)
        _written(lambda: table.write_csv(tmp_csv), csv)
    return pq, csv


def summarize(table: pl.DataFrame) -> dict[str, Any]:
    """Per-model (and per model x distance) aggregates: trees, mean off-target, mean errors."""

    def agg(df: pl.DataFrame) -> dict[str, Any]:
        def mean(col: str) -> float | None:
            values = df[col].drop_nulls()
            return None if values.len() == 0 else float(values.mean())  # type: ignore[arg-type]

        unc, cor = mean("error_uncorrected_m"), mean("error_corrected_m")
        return {
            "rows": df.height,
            "trees": df["tree_id"].n_unique(),
            "mean_offtarget_pct": mean("offtarget_pct"),
            "max_offtarget_pct": None if df.height == 0 else float(df["offtarget_pct"].max()),  # type: ignore[arg-type]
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


def write_summary(summary: dict[str, Any], path: str | Path) -> Path:
    """The summary as JSON, complete or not at all (:mod:`recorder.atomic`)."""
    out = Path(path)
    return write_text(out, json.dumps(summary, indent=2, sort_keys=True) + "\n")


def markdown_table(table: pl.DataFrame, max_rows: int = 200) -> str:
    """The table as GitHub markdown (for the Rerun results document)."""
    cols = [
        "tree_id",
        "distance_m",
        "model",
        "d_roll_deg",
        "d_pitch_deg",
        "d_yaw_deg",
        "n_points",
        "offtarget_pct",
        "error_uncorrected_m",
        "error_corrected_m",
    ]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in table.head(max_rows).iter_rows(named=True):
        cells = []
        for c in cols:
            v = row[c]
            cells.append("" if v is None else f"{v:.3f}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    if table.height > max_rows:
        lines.append(f"\n{table.height - max_rows} more rows in the results file.")
    return "\n".join(lines)
