"""The orchard in the row frame: two tree rows, trunks, trellis poles and wires, leaf voxels, grass.

The target row stands ``row_distance_m / 2`` to the right of the alley's middle (l < 0), the
neighbouring row as far to the left. Trees are tall-spindle apple trees: a trunk (vertical
cylinder) and a crown of leaf clusters (spheres of leaf voxels, each voxel kept with a fill
probability, so a beam can pass through the gaps), widest near the bottom and tapering to the top.
Leaves live in one voxel grid per row whose height is measured from the ground under the row, so
crowns follow the slope. Every tree's random shape comes from (seed, row, tree index), so a tree
is the same whatever the drive's length.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from recorder.sim.config import SimConfig
from recorder.sim.terrain import Terrain

FloatArray = NDArray[np.float64]
VOXEL_M = 0.04
ROW_HALF_WIDTH_M = 0.8
CROWN_BOTTOM_M = 0.6
LEAF_FILL = 0.75
WIRE_RADIUS_M = 0.002
POLE_RADIUS_M = 0.06
POLE_HEIGHT_M = 3.8
TARGET_ROW = "target"
NEIGHBOUR_ROW = "neighbour"


@dataclass(frozen=True)
class TreeSpec:
    """One tree position of a row; ``present`` is False for a gap in the row."""

    index: int
    row: str
    present: bool
    s: float
    lat: float
    height_m: float
    width_m: float
    trunk_radius_m: float


@dataclass(frozen=True)
class Cylinders:
    """Vertical cylinders (trunks, poles) as arrays: centre (s, l), radius, z range."""

    s: FloatArray
    lat: FloatArray
    radius: FloatArray
    z_lo: FloatArray
    z_hi: FloatArray
    material: NDArray[np.uint8]


class LeafGrid:
    """Leaf voxels of one row: occupancy and owning tree, indexed (s, l - l_row, z - ground)."""

    def __init__(self, terrain: Terrain, l_row: float, s_lo: float, s_hi: float, z_max: float) -> None:
        self.l_row = l_row
        self.s0 = s_lo
        self.ns = round((s_hi - s_lo) / VOXEL_M)
        self.nl = round(2 * ROW_HALF_WIDTH_M / VOXEL_M)
        self.nz = round(z_max / VOXEL_M)
        self.owner = np.zeros((self.ns, self.nl, self.nz), dtype=np.int32)  # tree index + 1, 0 = empty
        s_centres = s_lo + VOXEL_M * (np.arange(self.ns, dtype=np.float64) + 0.5)
        self.ground = terrain.height_at(s_centres, np.full(self.ns, l_row))
        self.terrain = terrain

    def ground_at(self, s: FloatArray) -> FloatArray:
        return self.terrain.height_at(s, np.full(np.shape(s), self.l_row))

    def index(self, s: FloatArray, lat: FloatArray, z: FloatArray) -> NDArray[np.int64]:
        """Flat voxel indices of points, -1 outside the grid."""
        i = np.floor((s - self.s0) * (1.0 / VOXEL_M)).astype(np.int64)
        ic = np.clip(i, 0, self.ns - 1)
        j = np.floor((lat - self.l_row + ROW_HALF_WIDTH_M) * (1.0 / VOXEL_M)).astype(np.int64)
        k = np.floor((z - self.ground[ic]) * (1.0 / VOXEL_M)).astype(np.int64)
        ok = (i == ic) & (j >= 0) & (j < self.nl) & (k >= 0) & (k < self.nz)
        flat = (i * self.nl + j) * self.nz + k
        return np.where(ok, flat, -1)

    def occupied(self, s: FloatArray, lat: FloatArray, z: FloatArray) -> NDArray[np.bool_]:
        idx = self.index(s, lat, z)
        flat = self.owner.reshape(-1)
        return (idx >= 0) & (flat[np.maximum(idx, 0)] > 0)

    def add_sphere(self, centre: FloatArray, radius: float, owner: int, rng: np.random.Generator) -> None:
        """Rasterise a leaf cluster (centre in s, l, z-above-ground) with gaps."""
        lo = np.floor((centre - radius - [self.s0, self.l_row - ROW_HALF_WIDTH_M, 0.0]) / VOXEL_M).astype(int)
        hi = np.ceil((centre + radius - [self.s0, self.l_row - ROW_HALF_WIDTH_M, 0.0]) / VOXEL_M).astype(int)
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, [self.ns, self.nl, self.nz])
        if np.any(hi <= lo):
            return
        gi = (np.arange(lo[0], hi[0]) + 0.5) * VOXEL_M + self.s0 - centre[0]
        gj = (np.arange(lo[1], hi[1]) + 0.5) * VOXEL_M + self.l_row - ROW_HALF_WIDTH_M - centre[1]
        gk = (np.arange(lo[2], hi[2]) + 0.5) * VOXEL_M - centre[2]
        d2 = gi[:, None, None] ** 2 + gj[None, :, None] ** 2 + gk[None, None, :] ** 2
        keep = (d2 <= radius * radius) & (rng.random(d2.shape) < LEAF_FILL)
        block = self.owner[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        block[keep & (block == 0)] = owner

    def voxels_of(self, owner: int) -> FloatArray:
        """Row-frame centres (N, 3) of the voxels owned by tree ``owner - 1``."""
        i, j, k = np.nonzero(self.owner == owner)
        s = self.s0 + (i + 0.5) * VOXEL_M
        lat = self.l_row - ROW_HALF_WIDTH_M + (j + 0.5) * VOXEL_M
        z = self.ground[i] + (k + 0.5) * VOXEL_M
        return np.stack([s, lat, z], -1)


class Orchard:
    """Both rows of a drive: tree specs, solid objects, leaf grids and grass heights."""

    def __init__(self, config: SimConfig, terrain: Terrain, s_lo: float, s_hi: float) -> None:
        self.config = config
        self.terrain = terrain
        self.s_lo, self.s_hi = s_lo, s_hi
        spacing = config.spacing_m
        self.l_target = -0.5 * config.row_distance_m
        self.l_neighbour = 0.5 * config.row_distance_m
        n = int(np.floor((s_hi - 2.0) / spacing)) + 1
        self.trees = [self._tree(TARGET_ROW, i, i * spacing, self.l_target) for i in range(n)]
        offset = 0.5 * spacing
        self.neighbour_trees = [
            self._tree(NEIGHBOUR_ROW, i, i * spacing + offset, self.l_neighbour) for i in range(n)
        ]
        rng = np.random.default_rng([config.seed, 31])
        self.grass_cell_m = 0.1
        n_grass = round((s_hi - s_lo) / self.grass_cell_m) + 2
        self.grass = rng.uniform(0.0, config.grass_height_m, (n_grass, 128)) * (
            rng.random((n_grass, 128)) < 0.7
        )

    def _tree(self, row: str, index: int, s: float, lat: float) -> TreeSpec:
        rng = np.random.default_rng([self.config.seed, 1 if row == TARGET_ROW else 2, index])
        present = bool(rng.random() >= self.config.missing_tree_rate)
        if row == TARGET_ROW and index == self.config.reference_tree:
            present = True
        return TreeSpec(
            index=index,
            row=row,
            present=present,
            s=s + rng.normal(0.0, 0.02),
            lat=lat + rng.normal(0.0, 0.02),
            height_m=self.config.tree_height_m * rng.uniform(0.9, 1.1),
            width_m=self.config.tree_width_m * rng.uniform(0.9, 1.1),
            trunk_radius_m=rng.uniform(0.035, 0.055),
        )

    @cached_property
    def cylinders(self) -> Cylinders:
        """Trunks of present trees and trellis poles of both rows."""
        rows: list[tuple[float, float, float, float, float, int]] = []
        for tree in self.trees + self.neighbour_trees:
            if tree.present:
                g = float(self.terrain.height_at(np.array([tree.s]), np.array([tree.lat]))[0])
                rows.append((tree.s, tree.lat, tree.trunk_radius_m, g - 0.2, g + 0.85 * tree.height_m, 2))
        spacing = self.config.spacing_m
        step = self.config.pole_every_trees * spacing
        for l_row, offset in ((self.l_target, -0.5), (self.l_neighbour, 0.0)):
            ps = np.arange(offset * spacing, self.s_hi, step)
            gp = self.terrain.height_at(ps, np.full(ps.shape, l_row))
            for si, gi in zip(ps.tolist(), gp.tolist(), strict=True):
                rows.append((si, l_row, POLE_RADIUS_M, gi - 0.2, gi + POLE_HEIGHT_M, 3))
        a = np.array(rows, dtype=np.float64).reshape(-1, 6)
        return Cylinders(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5].astype(np.uint8))

    @property
    def rows(self) -> tuple[float, float]:
        return self.l_target, self.l_neighbour

    @property
    def wire_span(self) -> tuple[float, float]:
        return -0.5 * self.config.spacing_m, self.s_hi

    def _grid(self, trees: list[TreeSpec], l_row: float, row_id: int) -> LeafGrid:
        z_max = self.config.tree_height_m * 1.1 + 0.4
        grid = LeafGrid(self.terrain, l_row, -1.5, self.s_hi, z_max)
        for tree in trees:
            if not tree.present:
                continue
            rng = np.random.default_rng([self.config.seed, 100 + row_id, tree.index])
            crown = tree.height_m - CROWN_BOTTOM_M
            n_clusters = int(90 * crown * tree.width_m / 3.4)
            # denser towards the bottom: z fraction ~ Beta(1.3, 1.8)
            zf = rng.beta(1.3, 1.8, n_clusters)
            radius_env = 0.5 * tree.width_m * (1.0 - zf) ** 0.8 + 0.05
            ang = rng.uniform(0, 2 * np.pi, n_clusters)
            rad = radius_env * np.sqrt(rng.random(n_clusters))
            cr = rng.uniform(0.08, 0.2, n_clusters) * (1.0 - 0.4 * zf)
            cs = tree.s + rad * np.cos(ang)
            cl = tree.lat + rad * np.sin(ang) * 0.8
            cz = CROWN_BOTTOM_M + zf * crown
            for k in range(n_clusters):
                grid.add_sphere(np.array([cs[k], cl[k], cz[k]]), float(cr[k]), tree.index + 1, rng)
        return grid

    @cached_property
    def target_leaves(self) -> LeafGrid:
        return self._grid(self.trees, self.l_target, 0)

    @cached_property
    def neighbour_leaves(self) -> LeafGrid:
        return self._grid(self.neighbour_trees, self.l_neighbour, 1)

    def grass_height(self, s: FloatArray, lat: FloatArray) -> FloatArray:
        """Grass height at ground points (0 where bare)."""
        i = np.clip(((s - self.s_lo) / self.grass_cell_m).astype(np.int64), 0, self.grass.shape[0] - 1)
        j = np.clip(((lat + 6.4) / self.grass_cell_m).astype(np.int64), 0, self.grass.shape[1] - 1)
        return self.grass[i, j]
