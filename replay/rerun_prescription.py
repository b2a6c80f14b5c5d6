"""The spray prescriptions in the recording: a spray map per nozzle distance, and the scores.

Logged once, static, when the replay ends, and only when it computed prescriptions. Per
sensor-to-nozzle distance one map (``/prescription/{d}``) of horizontal strips, all on the same
axis along the row (one pixel column per slice, :data:`SECTION_PX` pixel rows per section, the
top section up): the section-slices holding true canopy
(simulated drives), then per model its rates and, against the truth, what it sprayed on canopy,
missed and sprayed on air. Each strip is one image placed with a 2D translation, so a whole
drive costs a few images, not an entity per section-slice. The colour rule is
:func:`scores_markdown`, written from the same constants.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from blueprints import paths
from replay.prescribe import PrescriptionConfig
from replay.prescription_out import PrescriptionBlock
from replay.rerun_style import hex_color, ramp

#: Pixel rows per section (a slice is one column): a map of a minute's drive is some 300 slices
#: long and 6 sections high, so heights are drawn at half the scale of the row (0.25 m x 0.5 m
#: section-slices at 1 x 1 pixel) to fill a wide view.
SECTION_PX = 1
#: Pixel rows between two strips, and the row axis ticks (m) under the last one.
GAP_PX = 3
TICK_M = 10.0
#: The rate colour: dark grey at 0 % (no spray), then blue to light cyan at 100 %.
NO_SPRAY = (45, 45, 45)
RATE_LOW = (25, 60, 150)
RATE_HIGH = (190, 240, 255)
_RATE_STOPS = np.array([RATE_LOW, (40, 130, 230), RATE_HIGH], float)
#: Against the truth: canopy sprayed, canopy missed, air sprayed, air left alone.
HIT = (40, 200, 80)
MISS = (230, 40, 30)
AIR = (255, 170, 0)
CLEAR = NO_SPRAY
#: The true canopy strip: white where a section-slice holds true canopy.
TRUE_CANOPY = (245, 245, 245)
LABEL_COLOR = (200, 200, 200)
#: The strips' names, centred this far left of the map (pixels).
LABEL_X_PX = 14.0

UInt8Image = NDArray[np.uint8]


@dataclass(frozen=True)
class Strip:
    """One row of the map: its entity, its name on the map and its RGBA image."""

    path: str
    name: str
    image: UInt8Image


def rate_colors(rate_pct: NDArray[np.float64]) -> UInt8Image:
    """RGB of each rate: :data:`NO_SPRAY` at 0, else the blue ramp over (0, 100] %."""
    rgb = ramp(_RATE_STOPS, np.nan_to_num(rate_pct, nan=0.0) / 100.0)
    rgb[~(rate_pct > 0)] = NO_SPRAY
    return rgb


def score_colors(sprayed: NDArray[np.bool_], canopy: NDArray[np.bool_]) -> UInt8Image:
    """RGB of each section-slice against the truth: hit, miss, air or clear."""
    rgb = np.empty((*sprayed.shape, 3), np.uint8)
    rgb[:] = CLEAR
    rgb[sprayed & canopy] = HIT
    rgb[~sprayed & canopy] = MISS
    rgb[sprayed & ~canopy] = AIR
    return rgb


def _image(rgb: UInt8Image, known: NDArray[np.bool_]) -> UInt8Image:
    """(sections, slices) colours as an RGBA image: top section up, transparent where unknown."""
    rgba = np.concatenate([rgb, np.where(known, 255, 0).astype(np.uint8)[..., None]], axis=-1)
    return np.repeat(rgba[::-1], SECTION_PX, axis=0)


def map_strips(block: PrescriptionBlock, config: PrescriptionConfig, distance_m: float) -> list[Strip]:
    """The strips of one distance's map, top to bottom (module docstring); none without rows."""
    at = block.distance_m == distance_m
    if not at.any():
        return []
    k0, width = _columns(block, config.slice_m)
    threshold = config.table.canopy_threshold_pts_m2
    n_sec = block.rate_pct.shape[1]
    strips: list[Strip] = []
    truth = None
    for model in config.models:
        rows = at & (block.model == model)
        cols = np.round(block.row_start_m[rows] / config.slice_m).astype(np.int64) - k0
        rate = np.full((n_sec, width), np.nan)
        rate[:, cols] = block.rate_pct[rows].T
        true = np.full((n_sec, width), np.nan)
        true[:, cols] = block.true_density_pts_m2[rows].T
        known, scored = ~np.isnan(rate), ~np.isnan(true)
        if truth is None and scored.any():
            truth = true
            rgb = np.where((true >= threshold)[..., None], TRUE_CANOPY, CLEAR).astype(np.uint8)
            strips.append(Strip(paths.prescription_truth(distance_m), "true canopy", _image(rgb, scored)))
        rgb = rate_colors(rate)
        strips.append(Strip(paths.prescription_rate(model, distance_m), f"{model} rate", _image(rgb, known)))
        if scored.any():
            rgb = score_colors(rate > 0, true >= threshold)
            strips.append(
                Strip(paths.prescription_score(model, distance_m), f"{model} vs truth", _image(rgb, scored))
            )
    return strips


def _columns(block: PrescriptionBlock, slice_m: float) -> tuple[int, int]:
    """The first slice index of the drive and the number of slices up to its last (every map
    shares this axis, so the distances line up along the row)."""
    k = np.round(block.row_start_m / slice_m).astype(np.int64)
    return int(k.min()), int(k.max() - k.min() + 1)


def log_prescriptions(
    rec: rr.RecordingStream,
    block: PrescriptionBlock,
    config: PrescriptionConfig,
    scores: Sequence[dict[str, object]],
) -> None:
    """Every distance's spray map and the scores (module docstring), static."""
    if len(block):
        k0, width = _columns(block, config.slice_m)
        for d in config.distances_m:
            _log_map(rec, map_strips(block, config, d), d, k0 * config.slice_m, width, config.slice_m)
    rec.log(
        paths.PRESCRIPTION_SCORES,
        rr.TextDocument(scores_markdown(config, scores, len(block)), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )


def _log_map(
    rec: rr.RecordingStream, strips: list[Strip], distance_m: float, x0_m: float, width: int, slice_m: float
) -> None:
    if not strips:
        return
    pitch = strips[0].image.shape[0] + GAP_PX
    for i, s in enumerate(strips):
        rec.log(s.path, rr.Transform3D(translation=[0.0, i * pitch, 0.0]), static=True)
        rec.log(s.path, rr.Image(s.image, color_model="RGBA", magnification_filter="Nearest"), static=True)
    ticks_m = np.arange(np.ceil(x0_m / TICK_M) * TICK_M, x0_m + width * slice_m, TICK_M)
    names = [s.name for s in strips] + [f"{t + 0.0:g} m" for t in ticks_m]  # no "-0 m"
    # a label is drawn under its point: the strips' at their top edge, left of the map
    positions = [(-LABEL_X_PX, i * pitch - 1.0) for i in range(len(strips))]
    positions += [((t - x0_m) / slice_m, len(strips) * pitch - 1.0) for t in ticks_m]
    rec.log(
        paths.prescription_labels(distance_m),
        rr.Points2D(positions, radii=0.001, colors=[LABEL_COLOR], labels=names, show_labels=True),
        static=True,
    )


def scores_markdown(config: PrescriptionConfig, scores: Sequence[dict[str, object]], rows: int) -> str:
    """The spray scores per model and distance (simulated drives) and how to read the maps."""
    table = config.table
    pairs = zip(table.density_pts_m2, table.rate_pct, strict=True)
    steps = ", ".join(f"{r:g} % from {d:g}" for d, r in pairs)
    lines = [
        "# Spray prescriptions",
        "",
        "Spray on canopy: share of the section-slices holding true canopy that were sprayed; on "
        "air: share of the sprayed ones holding none (simulated drives).",
        "",
        f"{rows} prescriptions. Each map: a strip of one pixel column per {config.slice_m:g} m "
        "slice along the row (ticks in m) and one pixel row per section, the top section up "
        "(heights at half the row's scale); the same slice in the same column in every strip.",
        "",
        f"- rate: {hex_color(NO_SPRAY)} no spray; blue {hex_color(RATE_LOW)} to light "
        f"cyan {hex_color(RATE_HIGH)} for the rate up to 100 % ({steps} points/m^2)",
        "- true canopy: white where the section-slice's true density reaches "
        f"{table.canopy_threshold_pts_m2:g} points/m^2",
        f"- vs truth: green {hex_color(HIT)} canopy sprayed, red {hex_color(MISS)} canopy missed, "
        f"orange {hex_color(AIR)} air sprayed, grey {hex_color(CLEAR)} air not sprayed",
        "- transparent: no prescription (the nozzle never reached the slice)",
    ]
    if scores:
        lines += ["", "| model | d m | on canopy % | on air % |", "|---|---|---|---|"]
        for s in scores:
            lines.append(
                f"| {s['model']} | {s['distance_m']:.2f} | {_pct(s['spray_on_canopy_pct'])} | "
                f"{_pct(s['spray_on_air_pct'])} |"
            )
    return "\n".join(lines)


def _pct(value: object) -> str:
    return "-" if not isinstance(value, float | int) else f"{value:.1f}"


__all__ = ["Strip", "log_prescriptions", "map_strips", "rate_colors", "score_colors", "scores_markdown"]
