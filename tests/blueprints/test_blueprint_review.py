"""The review layout: it builds, saves under the app id, and the shipped .rbl is current."""

from __future__ import annotations

from pathlib import Path

import pytest
import rerun.chunk as rc

from blueprints import paths
from blueprints.review import SHIPPED_BLUEPRINT, blueprint_views, build_blueprint, save_blueprint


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
    assert classes.count("TimeSeries") == 3
    assert classes.count("TextDocument") == 1
    assert classes.count("2D") == 3 * 2  # density before, after, boundaries per distance
    origins = {v[2] for v in views}
    assert paths.WORLD in origins and paths.ATTITUDE in origins and paths.RESULTS in origins
    assert f"{paths.TREE_2D}/d4880/density_after" in origins
    assert f"{paths.TREE_2D}/d7320/density_after" not in origins


def test_paths_reject_unknown_attitude_axis() -> None:
    with pytest.raises(ValueError, match="attitude axis"):
        paths.attitude_series("heave")


def test_path_segments_are_exact() -> None:
    assert paths.distance_key(2.44) == "d2440"
    assert paths.distance_key(7.32) == "d7320"
    assert paths.tree_corrected(7, "rigid", 4.88) == "/world/trees/tree_007/rigid/d4880"
    assert paths.density_before("paper", 2.44) == "/tree/d2440/density_before/paper"


def test_build_blueprint_needs_a_distance() -> None:
    with pytest.raises(ValueError, match="distance"):
        build_blueprint(())
