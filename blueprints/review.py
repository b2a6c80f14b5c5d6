"""The review layout of a replay: did the correction work? Trees in 3D (scanned, corrected, true),
density and outlines per model, off-target and error per tree and against the nozzle distance,
the drive on a map and top-down, a legend and the results table.

``build_blueprint()`` is the one definition; the replay embeds it as the recording's default
blueprint and ``review.rbl`` beside this module is the same layout saved for ``rerun X.rrd
review.rbl`` (regenerate it with ``python -m blueprints.review``). The tree entities hold one row
per tree, so both 3D views show them over a window behind the time cursor (the last 10 m of row,
or 8 s on the clock): the trees just passed, each in its place along the row.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from blueprints import paths
from blueprints.prescription import (
    DEFAULT_DISTANCES_M,
    prescription_views,
    save_layout,
    scores_view,
    side_panels,
)
from canopycorr.correction import MODEL_NAMES

#: The trees shown at once: those of the last 10 m of row, or of the last 8 s on the clock
#: (10 m at the nominal 4.5 km/h), whichever timeline the time panel shows.
TREES_WINDOW_MM = 10_000
TREES_WINDOW_S = 8.0
SHIPPED_BLUEPRINT = Path(__file__).with_name("review.rbl")


def _density_tab(distance_m: float, models: Sequence[str]) -> rrb.Horizontal:
    """Density before, and after each model with its labelled outlines (scanned, corrected, true),
    each view with the colour scale (points per cell) and metre axes."""
    key = paths.distance_key(distance_m)
    guides = f"{paths.DENSITY_SCALE}/**"
    before = rrb.Spatial2DView(
        name=f"Density before {distance_m:.2f} m (points/cell)",
        origin=paths.TREE_2D,
        contents=[paths.density_before(distance_m), guides],
    )
    after = [
        rrb.Spatial2DView(
            name=f"{model} after {distance_m:.2f} m: density, outlines",
            origin=paths.TREE_2D,
            contents=[paths.density_after(model, distance_m), paths.boundary(model, distance_m), guides],
        )
        for model in models
    ]
    return rrb.Horizontal(before, *after, name=f"{distance_m:.2f} m ({key})")


def trees_window() -> list[rrb.VisibleTimeRange]:
    """The time ranges of the tree entities: trees behind the cursor, up to the window, on both
    the ``row_distance_mm`` and the ``clock`` timeline (each tree is one row of fixed entities)."""
    return [
        rrb.VisibleTimeRange(
            paths.TIMELINE_ROW_DISTANCE,
            start=rrb.TimeRangeBoundary.cursor_relative(seq=-TREES_WINDOW_MM),
            end=rrb.TimeRangeBoundary.cursor_relative(seq=0),
        ),
        rrb.VisibleTimeRange(
            paths.TIMELINE_CLOCK,
            start=rrb.TimeRangeBoundary.cursor_relative(seconds=-TREES_WINDOW_S),
            end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0),
        ),
    ]


def build_blueprint(
    distances_m: Sequence[float] = DEFAULT_DISTANCES_M,
    models: Sequence[str] = MODEL_NAMES,
    *,
    prescriptions: bool = False,
) -> rrb.Blueprint:
    """The review layout for the given sensor-to-nozzle distances (one density tab each) and
    models (one density view each per distance); with ``prescriptions`` the spray maps (a tab
    each, beside the trees) and the spray scores (beside the results)."""
    if not distances_m:
        raise ValueError("build_blueprint needs at least one sensor-to-nozzle distance")
    if not models:
        raise ValueError("build_blueprint needs at least one model")
    window = trees_window()
    # The row view shows the latest raw scan, and the trees over the same window as the trees
    # view. An entity with overrides gets only the visualizers named there: Points3D is named.
    row_view = rrb.Spatial3DView(
        name="Row: raw scans (by intensity) vs corrected canopies",
        origin=paths.WORLD,
        contents=["$origin/**", f"- {paths.TRUTH}/**"],
        eye_controls=rrb.EyeControls3D(tracking_entity=paths.VEHICLE),
        overrides={
            path: [rr.Points3D.from_fields().visualizer(), rrb.VisibleTimeRanges(window)]
            for path in paths.tree_entities(MODEL_NAMES, distances_m)
        },
    )
    trees_view = rrb.Spatial3DView(
        name="Trees: scanned, corrected, true",
        origin=paths.WORLD,
        contents=[f"+ {paths.TREES}/**", f"+ {paths.TRUTH}/**", f"- {paths.LIDAR_SCAN}"],
        time_ranges=window,
    )
    # Roll and pitch (a few degrees) apart from the heading (0-360): on one axis they would be flat.
    tilt_view = rrb.TimeSeriesView(
        name="Roll and pitch (deg)",
        origin=paths.ATTITUDE,
        contents=[paths.attitude_series("roll"), paths.attitude_series("pitch")],
    )
    heading_view = rrb.TimeSeriesView(
        name="Yaw (deg)", origin=paths.ATTITUDE, contents=[paths.attitude_series("yaw")]
    )
    legend = rrb.PlotLegend(corner=rrb.Corner2D.RightTop, visible=True)
    offtarget_view = rrb.TimeSeriesView(
        name="Off-target per tree (%)", origin=paths.OFFTARGET, contents="$origin/**", plot_legend=legend
    )
    error_view = rrb.TimeSeriesView(
        name="Error per tree against truth (m)", origin=paths.ERROR, contents="$origin/**", plot_legend=legend
    )
    offtarget_bars = rrb.BarChartView(
        name="Off-target vs nozzle distance (%, m)",
        origin=f"{paths.BY_DISTANCE}/offtarget",
        contents="$origin/**",
        plot_legend=legend,
    )
    error_bars = rrb.BarChartView(
        name="Error vs nozzle distance (m, m)",
        origin=f"{paths.BY_DISTANCE}/error",
        contents="$origin/**",
        plot_legend=legend,
    )
    top_view = rrb.Spatial2DView(name="Drive, top-down (ENU m; trees by residual)", origin=paths.TOP)
    map_view = rrb.MapView(name="Drive map (GNSS)", origin=paths.MAP)
    legend_view = rrb.TextDocumentView(name="Legend", origin=paths.LEGEND)
    results_view = rrb.TextDocumentView(name="Results", origin=paths.RESULTS)
    spray = prescription_views(distances_m) if prescriptions else []
    texts = [legend_view, results_view, *([scores_view()] if prescriptions else [])]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                # The trees first: the row view follows the vehicle up close, with the trees just
                # passed behind the camera until one zooms out.
                rrb.Tabs(trees_view, row_view, *spray),
                rrb.Tabs(*[_density_tab(d, models) for d in distances_m]),
                row_shares=[1, 1],
            ),
            rrb.Vertical(
                rrb.Tabs(offtarget_bars, error_bars),
                rrb.Tabs(offtarget_view, error_view, tilt_view, heading_view),
                rrb.Horizontal(rrb.Tabs(top_view, map_view), rrb.Tabs(*texts)),
                row_shares=[1, 1, 1],
            ),
            column_shares=[3, 2],
        ),
        # Opened at the end of the drive, every view holds data (the last trees); scrub back from there.
        *side_panels(rrb.TimePanel(timeline=paths.TIMELINE_CLOCK, state="collapsed", play_state="following")),
        auto_views=False,
        collapse_panels=False,
    )


def save_blueprint(path: str | Path, distances_m: Sequence[float] = DEFAULT_DISTANCES_M) -> Path:
    """Write the layout as an ``.rbl`` tagged with :data:`blueprints.paths.APP_ID`."""
    return save_layout(build_blueprint(distances_m), path)


def blueprint_views(path: str | Path) -> list[tuple[str, str, str]]:
    """(view class, name, origin) of every view in the blueprint store of an ``.rbl``/``.rrd``, sorted.

    Views carry random ids, so two saves of one layout differ byte for byte; this is what stays.
    """
    import rerun.chunk as rc

    reader = rc.RrdReader(str(path))
    views: list[tuple[str, str, str]] = []
    for entry in reader.blueprints():
        for chunk in reader.store(store=entry).stream().to_chunks():
            if not chunk.entity_path.startswith("/view/"):
                continue
            batch = chunk.to_record_batch()
            names = batch.schema.names
            if "ViewBlueprint:class_identifier" not in names:
                continue
            cls = batch.column("ViewBlueprint:class_identifier").to_pylist()
            name = batch.column("ViewBlueprint:display_name").to_pylist()
            origin = batch.column("ViewBlueprint:space_origin").to_pylist()
            views.extend((c[0], n[0], o[0]) for c, n, o in zip(cls, name, origin, strict=True))
    return sorted(views)


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else SHIPPED_BLUEPRINT
    print(save_blueprint(target))
