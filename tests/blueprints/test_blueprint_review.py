"""The review layout: it builds, saves under the app id, and the shipped .rbl is current."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pytest
import rerun.chunk as rc

from blueprints import paths
from blueprints.review import (
    SHIPPED_BLUEPRINT,
    TREES_WINDOW_MM,
    TREES_WINDOW_S,
    blueprint_views,
    build_blueprint,
    save_blueprint,
)
from canopycorr.correction import MODEL_NAMES

Range = dict[str, tuple[str, int, str, int]]  # timeline -> (start kind, start, end kind, end)


def _ranges(column: pa.Array) -> Range:
    """The VisibleTimeRanges of one blueprint row, with each boundary's kind spelled out."""
    items = column[0].values  # struct<timeline, range<start, end>> per timeline
    out: Range = {}
    for i in range(len(items)):
        timeline = items.field("timeline")[i].as_py()
        bounds = []
        for side in ("start", "end"):
            union = items.field("range").field(side)
            code = union.type_codes[i].as_py()
            kind = union.type.field(union.type.type_codes.index(code)).name
            bounds += [kind, union[i].as_py()]
        out[timeline] = (bounds[0], bounds[1], bounds[2], bounds[3])
    return out


def _time_ranges(rbl: Path) -> tuple[dict[str, Range], dict[str, dict[str, tuple[Range, set[str]]]]]:
    """View-level time ranges by view name, and per view the entity overrides: (time ranges,
    visualizers named there)."""
    reader = rc.RrdReader(str(rbl))
    names: dict[str, str] = {}
    views: dict[str, Range] = {}
    entity: dict[tuple[str, str], Range] = {}
    visualizers: dict[tuple[str, str], set[str]] = {}
    for store in reader.blueprints():
        for chunk in reader.store(store=store).stream().to_chunks():
            batch, parts = chunk.to_record_batch(), chunk.entity_path.split("/")
            if len(parts) < 3 or parts[1] != "view":
                continue
            view, columns = parts[2], batch.schema.names
            # /view/{id}/ViewContents/overrides{entity}/visualizers[/{visualizer id}]
            override = chunk.entity_path.partition("/ViewContents/overrides")[2].partition("/visualizers")[0]
            if "ViewBlueprint:display_name" in columns:
                names[view] = batch.column("ViewBlueprint:display_name")[0].values[0].as_py()
            if "VisibleTimeRanges:ranges" in columns:
                ranges = _ranges(batch.column("VisibleTimeRanges:ranges"))
                if override:
                    entity[(view, override)] = ranges
                else:
                    views[view] = ranges
            if "VisualizerInstruction:visualizer_type" in columns:
                kind = batch.column("VisualizerInstruction:visualizer_type")[0].values[0].as_py()
                visualizers.setdefault((view, override), set()).add(kind)
    per_entity: dict[str, dict[str, tuple[Range, set[str]]]] = {}
    for (view, path), ranges in entity.items():
        per_entity.setdefault(names[view], {})[path] = (ranges, visualizers.get((view, path), set()))
    return {names[v]: r for v, r in views.items()}, per_entity


def test_saved_blueprint_is_tagged_with_the_app_id(tmp_path: Path) -> None:
    out = save_blueprint(tmp_path / "review.rbl")
    entries = rc.RrdReader(str(out)).blueprints()
    assert [e.application_id for e in entries] == [paths.APP_ID]


def test_shipped_rbl_matches_build_blueprint(tmp_path: Path) -> None:
    fresh = blueprint_views(save_blueprint(tmp_path / "fresh.rbl"))
    assert blueprint_views(SHIPPED_BLUEPRINT) == fresh, "regenerate with: python -m blueprints.review"


def test_layout_has_the_review_views(tmp_path: Path) -> None:
    views = blueprint_views(save_blueprint(tmp_path / "r.rbl", distances_m=(2.44, 4.88)))
    classes = [v[0] for v in views]
    assert classes.count("3D") == 2
    assert classes.count("TimeSeries") == 4  # roll and pitch, yaw (its own axis), off-target, error
    assert classes.count("BarChart") == 2  # off-target and error against the nozzle distance
    assert classes.count("Map") == 1
    names = {v[1] for v in views}
    assert {"Roll and pitch (deg)", "Yaw (deg)", "Off-target per tree (%)", "Legend", "Results"} <= names
    assert classes.count("TextDocument") == 2  # legend, results
    # density before, and after each model with its outlines, per distance; the drive top-down
    assert classes.count("2D") == (1 + len(MODEL_NAMES)) * 2 + 1
    origins = {v[2] for v in views}
    assert {paths.WORLD, paths.ATTITUDE, paths.RESULTS, paths.LEGEND, paths.MAP, paths.TOP} <= origins
    assert {f"{paths.BY_DISTANCE}/offtarget", f"{paths.BY_DISTANCE}/error"} <= origins
    assert {"rigid after 4.88 m: density, outlines", "Density before 4.88 m (points/cell)"} <= names
    assert not any("7.32" in n for n in names)


def test_layout_follows_the_models_replayed(tmp_path: Path) -> None:
    views = blueprint_views(save_blueprint(tmp_path / "r.rbl", distances_m=(2.44,)))
    only = build_blueprint((2.44,), ("rigid",))
    only.save(paths.APP_ID, tmp_path / "rigid.rbl")
    names = {v[1] for v in blueprint_views(tmp_path / "rigid.rbl")}
    assert "rigid after 2.44 m: density, outlines" in names and not any(n.startswith("paper") for n in names)
    assert len(views) - len(names) == 2  # paper's and so3's density views
    with pytest.raises(ValueError, match="model"):
        build_blueprint((2.44,), ())


def test_paths_reject_unknown_attitude_axis() -> None:
    with pytest.raises(ValueError, match="attitude axis"):
        paths.attitude_series("heave")


def test_path_segments_are_exact() -> None:
    assert paths.distance_key(2.44) == "d2440"
    assert paths.distance_key(7.32) == "d7320"
    assert paths.tree_corrected("rigid", 4.88) == "/world/trees/rigid/d4880"
    assert paths.TREES_SCANNED == "/world/trees/scanned"
    assert paths.tree_entities(("paper", "rigid"), (2.44,)) == [
        "/world/trees/scanned",
        "/world/trees/paper/d2440",
        "/world/trees/rigid/d2440",
    ]
    assert paths.density_before(2.44) == "/tree/d2440/density_before"
    assert paths.density_after("so3", 2.44) == "/tree/d2440/density_after/so3"
    assert paths.tree_true(4.88) == "/world/truth/d4880"
    assert paths.by_distance("error", "none") == "/by_distance/error/none"
    with pytest.raises(ValueError, match="figure"):
        paths.by_distance("speed", "rigid")


def test_build_blueprint_needs_a_distance() -> None:
    with pytest.raises(ValueError, match="distance"):
        build_blueprint(())


@pytest.mark.parametrize("rbl", ["shipped", "fresh"])
def test_trees_are_shown_over_the_last_metres(rbl: str, tmp_path: Path) -> None:
    """The trees view (and the trees in the row view) show the trees behind the cursor."""
    path = SHIPPED_BLUEPRINT if rbl == "shipped" else save_blueprint(tmp_path / "r.rbl", distances_m=(2.44,))
    distances = (2.44, 4.88, 7.32) if rbl == "shipped" else (2.44,)
    window = {
        paths.TIMELINE_ROW_DISTANCE: ("CursorRelative", -TREES_WINDOW_MM, "CursorRelative", 0),
        paths.TIMELINE_CLOCK: ("CursorRelative", round(-TREES_WINDOW_S * 1e9), "CursorRelative", 0),
    }
    assert TREES_WINDOW_MM >= 5_000  # several trees at once, not only the latest
    views, per_entity = _time_ranges(path)
    assert views == {"Trees: scanned, corrected, true": window}
    row = per_entity.pop("Row: raw scans (by intensity) vs corrected canopies")
    assert per_entity == {}
    assert set(row) == set(paths.tree_entities(MODEL_NAMES, distances))
    assert all(r == (window, {"Points3D"}) for r in row.values())
    assert paths.LIDAR_SCAN not in row  # the raw scan stays the latest one
