"""Colours, colour scales and the static guides of the review layout (legend, scale, axes).

One place for what every colour in the recording means, so the legend the viewer shows is
written from the same constants the logging uses.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import rerun as rr
from numpy.typing import ArrayLike, NDArray

from blueprints import paths

if TYPE_CHECKING:
    from canopycorr.density import DensityMap

SCANNED_COLOR = (40, 200, 80)
#: Each model's predictions in their own colour (3D points and 2D outlines), the scan in green.
CORRECTED_COLORS = {"paper": (255, 140, 0), "so3": (200, 90, 230), "rigid": (0, 190, 230)}
#: The true canopy at spraying time (simulated drives): white, the reference the others aim at.
TRUE_COLOR = (245, 245, 245)
UNCORRECTED_COLOR = (170, 170, 170)
TRACK_COLOR = (80, 80, 255)
COLOR_NAMES = {
    SCANNED_COLOR: "green",
    CORRECTED_COLORS["paper"]: "orange",
    CORRECTED_COLORS["so3"]: "violet",
    CORRECTED_COLORS["rigid"]: "cyan",
    TRUE_COLOR: "white",
    UNCORRECTED_COLOR: "grey",
}
#: Density colour scale: points per cell from 0 to this (and above) on viridis.
DENSITY_MAX = 100
DENSITY_TICKS = (1, 25, 50, 75, 100)
#: Residual off-target colour scale on the map: green at 0 %, red at this and above.
OFFTARGET_MAX_PCT = 30.0
# viridis at 0, 1/4, 1/2, 3/4, 1 (matplotlib's values), interpolated linearly between.
_VIRIDIS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)
# intensity: dark blue (weak returns) through cyan and yellow to red (strong)
_INTENSITY = np.array([[30, 30, 120], [0, 160, 230], [120, 220, 120], [250, 220, 40], [230, 40, 30]], float)


def ramp(stops: NDArray[np.float64], f: ArrayLike) -> NDArray[np.uint8]:
    """RGB of each fraction in [0, 1] (clipped), linear between equally spaced colour stops."""
    x = np.clip(np.asarray(f, dtype=np.float64), 0.0, 1.0)
    knots = np.linspace(0.0, 1.0, stops.shape[0])
    rgb = np.stack([np.interp(x, knots, stops[:, j]) for j in range(3)], axis=-1)
    return np.round(rgb).astype(np.uint8)


#: Raw-scan colour per intensity value 0..255 (a lookup table: one gather per scan).
INTENSITY_LUT = ramp(_INTENSITY, np.sqrt(np.arange(256) / 255.0))


def density_colors(counts: ArrayLike) -> NDArray[np.uint8]:
    """Viridis colour of each count on the fixed scale 0..:data:`DENSITY_MAX` points per cell
    (whole counts from a lookup table of the same colours: one gather per map)."""
    c = np.asarray(counts)
    if c.dtype.kind in "iu":
        return _DENSITY_LUT[np.clip(c, 0, DENSITY_MAX)]
    return ramp(_VIRIDIS, c.astype(np.float64) / DENSITY_MAX)


_DENSITY_LUT = ramp(_VIRIDIS, np.arange(DENSITY_MAX + 1, dtype=np.float64) / DENSITY_MAX)


def density_points(m: DensityMap) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """The occupied cells of a density map as 2D points in metres (x right, z up drawn as -z: 2D
    views point y down) and their colours on the fixed scale (:func:`density_colors`)."""
    g = m.grid
    iz, ix = np.nonzero(m.counts)  # the occupied cells in row order, as a mask over the grid
    # The centres of those cells only: DensityGrid.cell_centers' values, without the whole grid.
    x = (g.index_origin[0] + ix + 0.5) * g.cell_size[0]
    z = (g.index_origin[1] + iz + 0.5) * g.cell_size[1]
    xy = np.column_stack([x, -z]).astype(np.float32)
    return xy, density_colors(m.counts[iz, ix])


def offtarget_colors(pct: ArrayLike) -> NDArray[np.uint8]:
    """Green (0 %) to yellow to red (:data:`OFFTARGET_MAX_PCT` and above); grey where unknown."""
    v = np.asarray(pct, dtype=np.float64)
    stops = np.array([[40, 200, 80], [250, 220, 40], [230, 40, 30]], float)
    rgb = ramp(stops, np.nan_to_num(v, nan=0.0) / OFFTARGET_MAX_PCT)
    rgb[~np.isfinite(v)] = UNCORRECTED_COLOR
    return rgb


def series_color(model: str, k: int, n: int) -> tuple[int, int, int]:
    """A model's colour (grey for ``none``), darker for the k-th of n distances (k = 0 is full)."""
    base = UNCORRECTED_COLOR if model == "none" else CORRECTED_COLORS[model]
    f = 1.0 - 0.45 * k / max(n - 1, 1)
    return (round(base[0] * f), round(base[1] * f), round(base[2] * f))


def hex_color(c: tuple[int, int, int]) -> str:
    """``#rrggbb`` of a colour (the legends name colours by it)."""
    return f"#{c[0]:02x}{c[1]:02x}{c[2]:02x}"


def legend_markdown(models: Sequence[str], simulated: bool) -> str:
    """What every colour of the layout means (the Legend view)."""
    rows = [
        ("scanned canopy (sensing time)", SCANNED_COLOR),
        *((f"{m} prediction (spraying time)", CORRECTED_COLORS[m]) for m in models),
    ]
    if simulated:
        rows.append(("true canopy at spraying time", TRUE_COLOR))
    rows.append(("no correction (series, bars)", UNCORRECTED_COLOR))
    lines = ["# Legend", "", "| colour | what |", "|---|---|"]
    lines += [f"| {COLOR_NAMES.get(c, '')} `{hex_color(c)}` | {what} |" for what, c in rows]
    lines += [
        "",
        "Series darken with distance (2.44 m brightest). Off-target per tree: against the truth "
        "the residual (share of the predicted outline off the true canopy), `none` the uncorrected; "
        "without truth the study's scanned-vs-corrected figure.",
        f"Density: points per cell, viridis 0..{DENSITY_MAX}+ (scale in each view). Map and "
        f"top view: trees by residual off-target, green 0 % to red {OFFTARGET_MAX_PCT:g} %+.",
        "Raw scans: by return intensity, blue (weak) to red (strong).",
    ]
    return "\n".join(lines)


def log_density_guides(rec: rr.RecordingStream) -> None:
    """The density views' colour scale (points per cell) and metre axes, static, in view metres
    (x right, z up drawn as -z)."""
    ticks = np.array(DENSITY_TICKS, dtype=np.float64)
    # A row of swatches under the x axis (a column beside the map would be cut off in narrow views).
    x = np.linspace(-2.0, 2.0, ticks.size)
    rec.log(
        f"{paths.DENSITY_SCALE}/colors",
        rr.Points2D(
            np.column_stack([x, np.full(ticks.size, 3.3)]),
            colors=density_colors(ticks),
            radii=0.12,
            labels=[f"{int(t)}{'+' if t == DENSITY_MAX else ''}" for t in ticks],
            show_labels=True,
        ),
        static=True,
    )
    rec.log(
        f"{paths.DENSITY_SCALE}/title",
        rr.Points2D([(0.0, 3.75)], radii=0.001, labels=["points per cell"], show_labels=True),
        static=True,
    )
    xs, zs = np.arange(-2, 3, 2), np.arange(-2, 3, 2)
    axes = [np.array([[-2.0, 2.2], [2.0, 2.2]]), np.array([[-2.2, -2.0], [-2.2, 2.0]])]
    axes += [np.array([[x, 2.2], [x, 2.3]], float) for x in xs]
    axes += [np.array([[-2.2, -z_], [-2.3, -z_]], float) for z_ in zs]
    rec.log(
        f"{paths.DENSITY_SCALE}/axes",
        rr.LineStrips2D(axes, colors=[(120, 120, 120)], radii=0.008),
        static=True,
    )
    labels = [f"x {x} m" for x in xs] + [f"z {z_} m" for z_ in zs]
    pos = np.array([(x, 2.45) for x in xs] + [(-2.55, -z_) for z_ in zs], dtype=np.float64)
    rec.log(
        f"{paths.DENSITY_SCALE}/ticks",
        rr.Points2D(pos, radii=0.001, colors=[(160, 160, 160)], labels=labels, show_labels=True),
        static=True,
    )
