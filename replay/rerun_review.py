"""The end-of-drive views of a recording: figures against the distance, the drive map, the table.

Logged once, static, when the replay ends: mean off-target and error per model at each
sensor-to-nozzle distance as bars (``BarChart`` with the distances as abscissa, each model's bars
a little apart), the GNSS track and the trees on a map (``GeoLineStrings`` / ``GeoPoints``: the
field has no network, so map tiles may be missing) and the same in local ENU metres (a top-down
2D view that needs no tiles), trees coloured by residual off-target; and the results table.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import polars as pl
import rerun as rr

from blueprints import paths
from canopycorr.geodesy import LocalTangentPlane
from replay.engine import TreeOutcome
from replay.rerun_style import TRACK_COLOR, offtarget_colors, series_color
from replay.results import markdown_table, results_table

#: Bar width and the spacing of the models' bars around each distance (metres of distance).
BAR_WIDTH_M = 0.4
TRACK_POINTS = 2000


def log_review(
    rec: rr.RecordingStream,
    outcomes: list[TreeOutcome],
    origin: object | None,
    models: Sequence[str],
    track_enu: np.ndarray | None = None,
) -> None:
    """Every end-of-drive view (module docstring)."""
    plane = origin if isinstance(origin, LocalTangentPlane) else None
    table = results_table(outcomes, plane)
    _log_by_distance(rec, table, models)
    _log_map(rec, table, plane, track_enu, models)
    text = f"# canopycorr replay results\n\n{table['tree_id'].n_unique()} trees.\n\n" + markdown_table(table)
    rec.log(paths.RESULTS, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)


def _means(table: pl.DataFrame, column: str) -> pl.DataFrame:
    return (
        table.group_by(["model", "distance_m"])
        .agg(pl.col(column).drop_nans().mean())
        .drop_nulls(column)
        .sort(["model", "distance_m"])
    )


def _log_by_distance(rec: rr.RecordingStream, table: pl.DataFrame, models: Sequence[str]) -> None:
    if table.height == 0:
        return
    truth = table["offtarget_residual_pct"].null_count() < table.height
    figures = {
        "offtarget": ("offtarget_residual_pct" if truth else "offtarget_pct", "offtarget_uncorrected_pct"),
        "error": ("error_corrected_m", "error_uncorrected_m"),
    }
    series = [*models, "none"]
    step = BAR_WIDTH_M
    for figure, (column, uncorrected) in figures.items():
        for j, model in enumerate(series):
            source = uncorrected if model == "none" else column
            sub = table if model == "none" else table.filter(pl.col("model") == model)
            means = _means(sub.with_columns(pl.lit(model).alias("model")), source)
            if means.height == 0:
                continue
            x = means["distance_m"].to_numpy() + (j - (len(series) - 1) / 2) * step
            rec.log(
                paths.by_distance(figure, model),
                rr.BarChart(
                    means[source].to_numpy(),
                    abscissa=x,
                    widths=np.full(x.size, step * 0.9, np.float32),
                    color=series_color(model, 0, 1),
                ),
                static=True,
            )


def _log_map(
    rec: rr.RecordingStream,
    table: pl.DataFrame,
    plane: LocalTangentPlane | None,
    track_enu: np.ndarray | None,
    models: Sequence[str],
) -> None:
    if track_enu is not None and track_enu.shape[0] >= 2:
        step = max(1, track_enu.shape[0] // TRACK_POINTS)
        track = track_enu[::step]
        rec.log(
            paths.TOP_TRACK, rr.LineStrips2D([track[:, :2] * [1.0, -1.0]], colors=[TRACK_COLOR]), static=True
        )
        if plane is not None:
            lat, lon, _ = plane.to_lla(track)
            rec.log(
                paths.MAP_TRACK,
                rr.GeoLineStrings(lat_lon=[np.column_stack([lat, lon])], colors=[TRACK_COLOR], radii=2.0),
                static=True,
            )
    if table.height == 0:
        return
    model = "rigid" if "rigid" in models else models[0]
    sub = table.filter(pl.col("model") == model)
    truth = sub["offtarget_residual_pct"].null_count() < sub.height
    column = "offtarget_residual_pct" if truth else "offtarget_pct"
    trees = (
        sub.group_by("tree_id")
        .agg(
            pl.col("tree_east_m").first(),
            pl.col("tree_north_m").first(),
            pl.col("tree_lat_deg").first(),
            pl.col("tree_lon_deg").first(),
            pl.col(column).mean(),
        )
        .sort("tree_id")
    )
    colors = offtarget_colors(trees[column].fill_null(np.nan).to_numpy())
    what = "residual" if truth else "off-target"
    labels = [
        f"tree {t}: {model} {what} {v:.1f} %" for t, v in zip(trees["tree_id"], trees[column], strict=True)
    ]
    east, north = trees["tree_east_m"].to_numpy(), trees["tree_north_m"].to_numpy()
    rec.log(
        paths.TOP_TREES,
        rr.Points2D(
            np.column_stack([east, -north]), colors=colors, radii=0.35, labels=labels, show_labels=False
        ),
        static=True,
    )
    if trees["tree_lat_deg"].null_count() == 0:
        rec.log(
            paths.MAP_TREES,
            rr.GeoPoints(
                lat_lon=np.column_stack([trees["tree_lat_deg"].to_numpy(), trees["tree_lon_deg"].to_numpy()]),
                colors=colors,
                radii=6.0,
            ),
            static=True,
        )
