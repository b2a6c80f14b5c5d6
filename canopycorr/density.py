"""Canopy density maps on the x-z plane (step 7 of the method), on one shared, snapped grid.

Cells are 0.15 m along x by 0.19 m along z. Cell edges sit at integer multiples of the cell size
(the grid's origin is snapped), so any two maps whose grids overlap agree on where every cell is;
:func:`shared_grid` sizes one grid to hold several clouds (a tree before and after correction) so
their maps compare cell by cell.

**Observed vs empty.** A count of 0 alone cannot tell a gap in the canopy from a place the map
knows nothing about. Each map therefore carries an ``observed`` mask: a cell is *observed* when it
holds at least one point or its centre lies inside the ``observed_region`` polygon given to
:func:`density_map` (the pipeline passes the canopy's boundary polygon: the envelope the sensor
measured, moved with the points for a corrected map). An observed cell with count 0 is a gap
inside the canopy; an unobserved cell lies outside the measured envelope. Without a region, only
cells holding points are observed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from canopycorr.checks import as_coords, positive, readonly
from canopycorr.errors import ConfigError, EmptyCloudError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

CELL_SIZE_M = (0.15, 0.19)
MAX_CELLS = 10_000_000
"""Largest grid :func:`shared_grid` builds (80 MB of counts): a tree spans a few thousand cells."""


@dataclass(frozen=True)
class DensityGrid:
    """A grid of ``shape`` = (nz, nx) cells of ``cell_size`` = (dx, dz) metres on the x-z plane.

    Cell (k, i) spans x in [(ix0 + i) dx, (ix0 + i + 1) dx) and z in [(iz0 + k) dz, (iz0 + k + 1) dz);
    ``index_origin`` = (ix0, iz0) are integers, so the origin is a multiple of the cell size.
    """

    index_origin: tuple[int, int]
    shape: tuple[int, int]
    cell_size: tuple[float, float] = CELL_SIZE_M

    def __post_init__(self) -> None:
        dx = positive(self.cell_size[0], "cell_size[0]")
        dz = positive(self.cell_size[1], "cell_size[1]")
        nz, nx = (int(v) for v in self.shape)
        if nz < 1 or nx < 1:
            raise ConfigError(f"grid shape must be at least (1, 1), got {self.shape!r}")
        object.__setattr__(self, "cell_size", (dx, dz))
        object.__setattr__(self, "shape", (nz, nx))
        object.__setattr__(self, "index_origin", (int(self.index_origin[0]), int(self.index_origin[1])))

    @property
    def origin(self) -> tuple[float, float]:
        """(x, z) of the grid's lower-left corner (metres)."""
        return self.index_origin[0] * self.cell_size[0], self.index_origin[1] * self.cell_size[1]

    @property
    def x_edges(self) -> FloatArray:
        return (self.index_origin[0] + np.arange(self.shape[1] + 1, dtype=np.float64)) * self.cell_size[0]

    @property
    def z_edges(self) -> FloatArray:
        return (self.index_origin[1] + np.arange(self.shape[0] + 1, dtype=np.float64)) * self.cell_size[1]

    @property
    def cell_area_m2(self) -> float:
        return self.cell_size[0] * self.cell_size[1]

    def cell_indices(self, points: ArrayLike) -> tuple[IntArray, IntArray, BoolArray]:
        """(iz, ix, inside) of each (N, 3) point's cell; ``inside`` is False off the grid."""
        p = as_coords(points, "points", 3)
        ix = np.floor(p[:, 0] / self.cell_size[0]).astype(np.int64) - self.index_origin[0]
        iz = np.floor(p[:, 2] / self.cell_size[1]).astype(np.int64) - self.index_origin[1]
        inside = (ix >= 0) & (ix < self.shape[1]) & (iz >= 0) & (iz < self.shape[0])
        return iz, ix, inside

    def cell_centers(self) -> tuple[FloatArray, FloatArray]:
        """(x, z) of every cell centre, each of shape (nz, nx)."""
        xc = (self.index_origin[0] + np.arange(self.shape[1]) + 0.5) * self.cell_size[0]
        zc = (self.index_origin[1] + np.arange(self.shape[0]) + 0.5) * self.cell_size[1]
        return np.meshgrid(xc, zc)


def shared_grid(*clouds: ArrayLike, cell_size: tuple[float, float] = CELL_SIZE_M) -> DensityGrid:
    """The smallest snapped grid holding every point of every (N, 3) cloud (empty clouds allowed)."""
    dx = positive(cell_size[0], "cell_size[0]")
    dz = positive(cell_size[1], "cell_size[1]")
    arrays = [as_coords(c, f"clouds[{i}]", 3) for i, c in enumerate(clouds)]
    arrays = [a for a in arrays if a.shape[0]]
    if not arrays:
        raise EmptyCloudError("shared_grid needs at least one point in the clouds given")
    ix = np.concatenate([np.floor(a[:, 0] / dx) for a in arrays]).astype(np.int64)
    iz = np.concatenate([np.floor(a[:, 2] / dz) for a in arrays]).astype(np.int64)
    ix0, iz0 = int(ix.min()), int(iz.min())
    shape = (int(iz.max()) - iz0 + 1, int(ix.max()) - ix0 + 1)
    if shape[0] * shape[1] > MAX_CELLS:
        raise ConfigError(
            f"shared_grid: the clouds span {shape[1] * dx:.3g} m in x by {shape[0] * dz:.3g} m in z, "
            f"{shape[0] * shape[1]:,} cells of {dx} x {dz} m (at most {MAX_CELLS:,}); crop them first"
        )
    return DensityGrid((ix0, iz0), shape, (dx, dz))


@dataclass(frozen=True, eq=False)
class DensityMap:
    """Point counts per cell (nz, nx) and the ``observed`` mask (see the module docstring).

    ``n_outside`` counts input points that fell off the grid, so ``counts.sum() + n_outside``
    is always the number of points given.
    """

    grid: DensityGrid
    counts: IntArray
    observed: BoolArray
    n_outside: int = 0

    @property
    def n_points(self) -> int:
        return int(self.counts.sum())

    @property
    def empty_observed(self) -> BoolArray:
        """Observed cells without points: gaps inside the canopy."""
        return self.observed & (self.counts == 0)


def observed_cells(grid: DensityGrid, region_xz: ArrayLike | shapely.Geometry) -> BoolArray:
    """Cells of ``grid`` whose centre lies inside (or on the edge of) a polygon in x-z."""
    geom = region_xz if isinstance(region_xz, shapely.Geometry) else shapely.Polygon(np.asarray(region_xz))
    xc, zc = grid.cell_centers()
    return np.asarray(shapely.intersects_xy(geom, xc, zc), dtype=bool)


def density_map(
    points: ArrayLike,
    grid: DensityGrid,
    *,
    observed_region: ArrayLike | shapely.Geometry | None = None,
) -> DensityMap:
    """Count (N, 3) points per cell of ``grid`` (x and z; y ignored) with ``np.bincount``.

    ``observed_region`` is a polygon in x-z (vertex array (K, 2) or a shapely geometry); cells
    holding points are observed regardless.
    """
    p = as_coords(points, "points", 3)
    iz, ix, inside = grid.cell_indices(p)
    nz, nx = grid.shape
    flat = iz[inside] * nx + ix[inside]
    counts = np.bincount(flat, minlength=nz * nx).astype(np.int64).reshape(nz, nx)
    observed = counts > 0
    if observed_region is not None:
        observed |= observed_cells(grid, observed_region)
    return DensityMap(grid, readonly(counts), readonly(observed), int(p.shape[0] - flat.size))


def count_difference(before: DensityMap, after: DensityMap) -> IntArray:
    """Cell-by-cell ``after.counts - before.counts``; both maps must share one grid."""
    if before.grid != after.grid:
        raise ConfigError(f"density maps are on different grids: {before.grid} vs {after.grid}")
    return after.counts - before.counts
