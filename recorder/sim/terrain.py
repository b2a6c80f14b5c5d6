"""Terrain of the simulated orchard: a smooth height field in the row frame, with site presets.

Row frame: ``s`` metres along the row (direction of travel), ``l`` metres to the left of the alley's
middle, ``z`` up. The ground is ``h(s, l) = H(s) + l * T(s)``: ``H`` integrates the longitudinal
grade, ``T`` is the tangent of the cross slope, so the ground is exactly straight across the row
(what a LiDAR scan plane across the row sees) and curves along it. The vehicle's path ``l = P(s)``
(heading offsets and steering wander) lives on the same grid.

The presets repeat a pattern along the row: the knot values at the reference tree and at the
study's sensor-to-nozzle distances, linearly interpolated (so the grade changes sharply at the
knots), mirrored after the last knot and periodic, so every reference-like tree sees the same
changes. :mod:`recorder.sim.vehicle` tunes the knot values until the vehicle's attitude meets the
study's table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
GRID_STEP_M = 0.01

# (distance after the reference tree m, roll, pitch, yaw) from method.md's table.
SITE_TARGETS: dict[str, tuple[tuple[float, float, float, float], ...]] = {
    "flat": ((0.0, 0.0, 0.0, 136.0), (7.32, 0.0, 0.0, 136.0)),
    "site1": (
        (0.0, 2.32, 12.04, 136.16),
        (2.44, 2.32 + 1.29, 12.04 + 4.68, 136.16 + 0.02),
        (4.88, 2.32 + 3.36, 12.04 + 8.77, 136.16 + 0.39),
        (7.32, 2.32 + 4.83, 12.04 + 13.46, 136.16 + 0.57),
    ),
    "site2": (
        (0.0, 9.38, 0.79, 135.38),
        (2.44, 9.38 + 2.54, 0.79 + 1.28, 135.38 + 0.39),
        (4.88, 9.38 + 2.89, 0.79 + 1.94, 135.38 + 0.61),
        (7.32, 9.38 + 3.15, 0.79 + 2.27, 135.38 + 0.73),
    ),
    "site3": (
        (0.0, 7.95, 9.73, 136.55),
        (2.44, 7.95 + 4.73, 9.73 + 7.95, 136.55 + 0.41),
        (4.88, 7.95 + 6.93, 9.73 + 10.24, 136.55 + 1.22),
        (7.32, 7.95 + 8.79, 9.73 + 14.06, 136.55 + 0.71),
    ),
}


def fold(u: FloatArray, period_half: float) -> FloatArray:
    """Triangle fold: 0 at 0, ``period_half`` at ``period_half``, mirrored and periodic."""
    return np.abs(np.mod(u + period_half, 2.0 * period_half) - period_half)


@dataclass(frozen=True)
class Pattern:
    """Knot positions (m after the anchor) and the grade, cross-slope and heading values there (deg)."""

    anchor_s: float
    knots_m: tuple[float, ...]
    grade_deg: tuple[float, ...]
    cross_deg: tuple[float, ...]
    heading_deg: tuple[float, ...]

    def evaluate(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(grade, cross slope, heading offset) in degrees at along-row positions ``s``."""
        knots = np.asarray(self.knots_m)
        u = fold(np.asarray(s) - self.anchor_s, float(knots[-1]))
        return (
            np.interp(u, knots, self.grade_deg),
            np.interp(u, knots, self.cross_deg),
            np.interp(u, knots, self.heading_deg),
        )

    def mean_heading_deg(self) -> float:
        """Mean heading offset over one period (linear pieces: trapezoid rule is exact)."""
        knots = np.asarray(self.knots_m)
        return float(np.trapezoid(self.heading_deg, knots) / knots[-1])


@dataclass(frozen=True)
class Terrain:
    """Height field and vehicle path tabulated on a uniform along-row grid."""

    s0: float
    step: float
    height: FloatArray  # H(s)
    grade: FloatArray  # dH/ds
    cross: FloatArray  # T(s)
    cross_rate: FloatArray  # dT/ds
    path: FloatArray  # P(s), the vehicle's lateral position
    path_rate: FloatArray  # dP/ds

    @classmethod
    def build(cls, pattern: Pattern, s_lo: float, s_hi: float, wander: FloatArray | None = None) -> Terrain:
        """Tabulate ``pattern`` on [s_lo, s_hi]; ``wander`` (same grid) adds to the path."""
        n = round((s_hi - s_lo) / GRID_STEP_M) + 1
        s = s_lo + GRID_STEP_M * np.arange(n, dtype=np.float64)
        g, c, psi = pattern.evaluate(s)
        grade = np.tan(np.deg2rad(g))
        height = _integrate(grade, GRID_STEP_M)
        height -= np.interp(0.0, s, height)
        cross = np.tan(np.deg2rad(c))
        path_rate = np.tan(-np.deg2rad(psi - pattern.mean_heading_deg()))
        path = _integrate(path_rate, GRID_STEP_M)
        path -= path.mean()
        if wander is not None:
            path = path + wander
            path_rate = np.gradient(path, GRID_STEP_M)
        return cls(s_lo, GRID_STEP_M, height, grade, cross, np.gradient(cross, GRID_STEP_M), path, path_rate)

    @property
    def s_range(self) -> tuple[float, float]:
        return self.s0, self.s0 + self.step * (len(self.height) - 1)

    def _lerp(self, tables: tuple[FloatArray, ...], s: FloatArray) -> list[FloatArray]:
        """Each table (all on this grid) linearly interpolated at ``s``; one cell lookup for all."""
        x = (np.asarray(s, dtype=np.float64) - self.s0) / self.step
        i, w = _cell(x, len(self.height) - 2)
        i1, w0 = i + 1, 1.0 - w
        return [table.take(i) * w0 + table.take(i1) * w for table in tables]

    def height_at(self, s: FloatArray, lat: FloatArray) -> FloatArray:
        """Ground height at row-frame (s, l)."""
        height, cross = self._lerp((self.height, self.cross), s)
        return height + np.asarray(lat) * cross

    def height_and_slope(self, s: FloatArray, lat: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(h, dh/ds, dh/dl) at (s, l), for Newton steps of the ray intersection."""
        x = (np.asarray(s, dtype=np.float64) - self.s0) * (1.0 / self.step)
        i, w = _cell(x, len(self.height) - 2)
        w1 = 1.0 - w
        i1 = i + 1
        t = self.cross.take(i) * w1 + self.cross.take(i1) * w
        h = self.height.take(i) * w1 + self.height.take(i1) * w + lat * t
        dhs = (
            self.grade.take(i) * w1
            + self.grade.take(i1) * w
            + lat * (self.cross_rate.take(i) * w1 + self.cross_rate.take(i1) * w)
        )
        return h, dhs, t

    def path_at(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Vehicle path (lateral position, its slope dP/ds) at ``s``."""
        path, rate = self._lerp((self.path, self.path_rate), s)
        return path, rate


def _cell(x: FloatArray, last: int) -> tuple[NDArray[np.int64], FloatArray]:
    """Grid cell index (truncated, clamped to 0..last) and the weight in it (clamped to 0..1);
    ``np.clip`` spelled as in-place maximum/minimum, which skips its per-call overhead."""
    i = np.asarray(np.asarray(x).astype(np.int64))
    np.maximum(i, 0, out=i)
    np.minimum(i, last, out=i)
    w = np.asarray(x - i)
    np.maximum(w, 0.0, out=w)
    np.minimum(w, 1.0, out=w)
    return i, w


def _integrate(rate: FloatArray, step: float) -> FloatArray:
    out = np.empty_like(rate)
    out[0] = 0.0
    np.cumsum(0.5 * (rate[1:] + rate[:-1]) * step, out=out[1:])
    return out
