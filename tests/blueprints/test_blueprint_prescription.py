"""The spray-map layout: its own .rbl is current, and the review shows it only with prescriptions."""

from __future__ import annotations

from pathlib import Path

import pytest

from blueprints import paths
from blueprints.prescription import (
    SHIPPED_PRESCRIPTION_BLUEPRINT,
    build_prescription_blueprint,
    save_prescription_blueprint,
)
from blueprints.review import blueprint_views, build_blueprint


def test_shipped_prescription_rbl_matches_the_layout(tmp_path: Path) -> None:
    fresh = blueprint_views(save_prescription_blueprint(tmp_path / "fresh.rbl"))
    assert blueprint_views(SHIPPED_PRESCRIPTION_BLUEPRINT) == fresh, (
        "regenerate: python -m blueprints.prescription"
    )
    origins = {origin for _, _, origin in fresh}
    assert origins == {paths.prescription_map(d) for d in (2.44, 4.88, 7.32)} | {paths.PRESCRIPTION_SCORES}


def test_review_shows_the_spray_maps_only_with_prescriptions(tmp_path: Path) -> None:
    def spray_origins(prescriptions: bool) -> set[str]:
        out = tmp_path / f"review-{prescriptions}.rbl"
        build_blueprint((2.44, 7.32), ("rigid",), prescriptions=prescriptions).save(paths.APP_ID, out)
        return {o for _, _, o in blueprint_views(out) if o.startswith(paths.PRESCRIPTION)}

    assert spray_origins(False) == set()
    assert spray_origins(True) == {
        paths.prescription_map(2.44),
        paths.prescription_map(7.32),
        paths.PRESCRIPTION_SCORES,
    }


def test_the_layout_needs_a_distance() -> None:
    with pytest.raises(ValueError, match="at least one"):
        build_prescription_blueprint(())
