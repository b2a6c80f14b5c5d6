"""The spray-map layout: per nozzle distance the map of every model's prescriptions along the row,
and the spray scores (recordings of ``replay --prescription-out``).

``prescription_views()`` are the views, a tab per distance; the review layout shows them when
the replay computed prescriptions (``build_blueprint(..., prescriptions=True)``), and
``build_prescription_blueprint()`` is a layout of its own, shipped as ``prescription.rbl`` beside
this module for ``rerun X.rrd prescription.rbl`` (regenerate it with ``python -m
blueprints.prescription``).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import rerun.blueprint as rrb

from blueprints import paths

DEFAULT_DISTANCES_M = (2.44, 4.88, 7.32)
SHIPPED_PRESCRIPTION_BLUEPRINT = Path(__file__).with_name("prescription.rbl")


def spray_map_view(distance_m: float) -> rrb.Spatial2DView:
    """One distance's spray map: its strips (true canopy, per model rate and against the truth)."""
    return rrb.Spatial2DView(
        name=f"Spray map {distance_m:.2f} m (rates; vs truth on simulated drives)",
        origin=paths.prescription_map(distance_m),
        contents="$origin/**",
    )


def scores_view() -> rrb.TextDocumentView:
    return rrb.TextDocumentView(name="Spray scores", origin=paths.PRESCRIPTION_SCORES)


def prescription_views(distances_m: Sequence[float]) -> list[rrb.Spatial2DView]:
    """A spray map per sensor-to-nozzle distance."""
    return [spray_map_view(d) for d in distances_m]


def build_prescription_blueprint(distances_m: Sequence[float] = DEFAULT_DISTANCES_M) -> rrb.Blueprint:
    """Every distance's spray map one above the other, the scores and colour rule beside them."""
    if not distances_m:
        raise ValueError("build_prescription_blueprint needs at least one sensor-to-nozzle distance")
    maps = rrb.Horizontal(rrb.Vertical(*prescription_views(distances_m)), scores_view(), column_shares=[4, 1])
    return rrb.Blueprint(
        maps, *side_panels(rrb.TimePanel(state="collapsed")), auto_views=False, collapse_panels=False
    )


def side_panels(time_panel: rrb.TimePanel) -> tuple[rrb.TimePanel, rrb.SelectionPanel, rrb.BlueprintPanel]:
    """The panels of every layout here: the given time panel, the others collapsed (the views get
    the window)."""
    return time_panel, rrb.SelectionPanel(state="collapsed"), rrb.BlueprintPanel(state="collapsed")


def save_layout(blueprint: rrb.Blueprint, path: str | Path) -> Path:
    """Write a layout as an ``.rbl`` tagged with :data:`blueprints.paths.APP_ID`."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    blueprint.save(paths.APP_ID, out)
    return out


def save_prescription_blueprint(path: str | Path, distances_m: Sequence[float] = DEFAULT_DISTANCES_M) -> Path:
    """Write the spray-map layout as an ``.rbl`` (:func:`save_layout`)."""
    return save_layout(build_prescription_blueprint(distances_m), path)


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else SHIPPED_PRESCRIPTION_BLUEPRINT
    print(save_prescription_blueprint(target))
