"""Prescriptions in the Rerun recording: the spray maps and scores, read back from the .rrd."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
import rerun.chunk as rc
from replay_fixtures import rrd_entity_paths, sim_drive

from blueprints import paths
from blueprints.prescription import prescription_views, scores_view
from blueprints.review import blueprint_views
from canopycorr.prescription import DEFAULT_RATE_TABLE, DEFAULT_SECTIONS
from replay.engine import ReplayConfig
from replay.prescription_out import read_prescriptions
from replay.rerun_prescription import AIR, HIT, MISS, NO_SPRAY, SECTION_PX, rate_colors, score_colors
from replay.run import ReplayFiles, replay_drive

DISTANCES = (2.44, 4.88, 7.32)
MODELS = ("none", "rigid")
CONFIG = ReplayConfig(models=("rigid",), distances_m=DISTANCES, workers=0)


@pytest.fixture(scope="module")
def prescribed(sim_cache: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[ReplayFiles, Path, Path]:
    """The short site3 drive replayed to an .rrd with prescriptions (no raw scans: smaller)."""
    out = tmp_path_factory.mktemp("prescview")
    rrd, table = out / "r.rrd", out / "p.parquet"
    drive = sim_drive(sim_cache, "site3")
    files = replay_drive(drive, CONFIG, rrd=rrd, prescription_out=table, progress=False, raw="none")
    return files, rrd, table


def _static_images(rrd: Path) -> dict[str, np.ndarray]:
    """Every static image of the recording, as (height, width, 4) RGBA, by entity path."""
    reader = rc.RrdReader(str(rrd))
    store = reader.store(store=reader.recordings()[0])
    images: dict[str, np.ndarray] = {}
    for ch in store.stream().to_chunks():
        rb = ch.to_record_batch()
        if not ch.is_static or "Image:format" not in rb.schema.names:
            continue
        fmt = rb.column("Image:format").to_pylist()[-1][0]
        buf = np.asarray(rb.column("Image:buffer").to_pylist()[-1][0], np.uint8)
        images[ch.entity_path] = buf.reshape(fmt["height"], fmt["width"], 4)
    return images


def _grid(table: pl.DataFrame, model: str, d: float, column: str) -> np.ndarray:
    """(slices in the drive's order, sections) of one column of the prescriptions file."""
    sub = table.filter((pl.col("model") == model) & (pl.col("distance_m") == d)).sort(
        ["row_start_m", "section"]
    )
    return sub[column].to_numpy().reshape(-1, len(DEFAULT_SECTIONS))


def _pixels(image: np.ndarray, color: tuple[int, int, int]) -> int:
    opaque = image[..., 3] == 255
    return int((opaque & (image[..., :3] == color).all(axis=-1)).sum())


def test_every_distance_and_model_has_its_strips(prescribed: tuple[ReplayFiles, Path, Path]) -> None:
    files, rrd, table_path = prescribed
    table, _ = read_prescriptions(table_path)
    images = _static_images(rrd)
    slices = np.round(table["row_start_m"].to_numpy() / 0.25).astype(int)
    width = int(slices.max() - slices.min() + 1)
    want = {paths.prescription_truth(d) for d in DISTANCES}
    want |= {
        f(m, d)
        for m in MODELS
        for d in DISTANCES
        for f in (paths.prescription_rate, paths.prescription_score)
    }
    assert want == {p for p in images if p.startswith(paths.PRESCRIPTION)}
    for path in want:  # one shared axis along the row: the distances line up slice by slice
        assert images[path].shape == (len(DEFAULT_SECTIONS) * SECTION_PX, width, 4), path
    assert {paths.prescription_labels(d) for d in DISTANCES} | {
        paths.PRESCRIPTION_SCORES
    } <= rrd_entity_paths(rrd)
    assert files.prescriptions is not None and len(files.prescriptions.spray) == len(MODELS) * len(DISTANCES)


@pytest.mark.parametrize("model", MODELS)
def test_the_maps_count_what_the_file_says(prescribed: tuple[ReplayFiles, Path, Path], model: str) -> None:
    """Sprayed, missed and air section-slices in the images are the prescriptions file's."""
    _, rrd, table_path = prescribed
    table, _ = read_prescriptions(table_path)
    images = _static_images(rrd)
    threshold = DEFAULT_RATE_TABLE.canopy_threshold_pts_m2
    for d in DISTANCES:
        rate = _grid(table, model, d, "rate_pct")
        canopy = _grid(table, model, d, "true_density_pts_m2") >= threshold
        sprayed = rate > 0
        rate_img, score_img = (
            images[paths.prescription_rate(model, d)],
            images[paths.prescription_score(model, d)],
        )
        assert int((rate_img[..., 3] == 255).sum()) == rate.size * SECTION_PX
        assert _pixels(rate_img, NO_SPRAY) == int((~sprayed).sum()) * SECTION_PX
        assert _pixels(score_img, MISS) == int((canopy & ~sprayed).sum()) * SECTION_PX
        assert _pixels(score_img, AIR) == int((~canopy & sprayed).sum()) * SECTION_PX
        assert _pixels(score_img, HIT) == int((canopy & sprayed).sum()) * SECTION_PX > 0


def test_the_top_section_is_drawn_at_the_top(prescribed: tuple[ReplayFiles, Path, Path]) -> None:
    _, rrd, table_path = prescribed
    table, _ = read_prescriptions(table_path)
    k = np.round(table["row_start_m"].to_numpy() / 0.25).astype(int)
    sub = table.filter((pl.col("model") == "rigid") & (pl.col("distance_m") == 4.88)).sort(
        ["row_start_m", "section"]
    )
    cols = np.round(sub.filter(pl.col("section") == 0)["row_start_m"].to_numpy() / 0.25).astype(int) - k.min()
    rate = _grid(table, "rigid", 4.88, "rate_pct")
    image = _static_images(rrd)[paths.prescription_rate("rigid", 4.88)]
    for row, section in ((0, -1), (-1, 0)):
        assert (image[row, cols, :3] == rate_colors(rate[:, section])).all()


def test_the_colour_rule() -> None:
    assert rate_colors(np.array([0.0]))[0].tolist() == list(NO_SPRAY)
    assert len({tuple(c) for c in rate_colors(np.array([30.0, 60.0, 100.0]))}) == 3
    sprayed, canopy = np.array([True, False, True, False]), np.array([True, True, False, False])
    assert [tuple(c) for c in score_colors(sprayed, canopy)] == [HIT, MISS, AIR, NO_SPRAY]


def test_the_layout_shows_the_maps_it_is_logged_with(prescribed: tuple[ReplayFiles, Path, Path]) -> None:
    _, rrd, _ = prescribed
    logged = rrd_entity_paths(rrd)
    views = {(name, origin) for _, name, origin in blueprint_views(rrd)}
    spray = {(v.name, str(v.origin)) for v in [*prescription_views(DISTANCES), scores_view()]}
    assert len(spray) == len(DISTANCES) + 1 and spray <= views
    for _, origin in spray:  # every view's origin holds logged entities
        assert any(p == origin or p.startswith(origin + "/") for p in logged), origin


def test_nothing_is_logged_without_prescriptions(sim_cache: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "plain.rrd"
    config = ReplayConfig(models=("rigid",), distances_m=(2.44,), workers=0)
    replay_drive(sim_drive(sim_cache, "site3"), config, rrd=rrd, progress=False, raw="none")
    assert not {p for p in rrd_entity_paths(rrd) if p.startswith(paths.PRESCRIPTION)}
    assert not [v for v in blueprint_views(rrd) if v[2].startswith(paths.PRESCRIPTION)]
