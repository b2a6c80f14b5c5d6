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

from collections import OrderedDict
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
MAX_CLUSTER_RADIUS_M = 0.2
TILE_VOXELS = 200  # 8 m of row
MAX_TILES = 6
MAX_SPAN_TILES = 3  # tiles one occupancy lookup may span (a concatenated copy of them)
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


def _unit_hash(i: NDArray[np.int64], j: NDArray[np.int64], k: NDArray[np.int64], seed: int) -> FloatArray:
    """A uniform [0, 1) number per global voxel (splitmix64 of its indices and the seed)."""
    with np.errstate(over="ignore"):
        x = (
            i.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
            ^ j.astype(np.uint64) * np.uint64(0xBF58476D1CE4E5B9)
            ^ k.astype(np.uint64) * np.uint64(0x94D049BB133111EB)
            ^ np.uint64(seed & 0xFFFFFFFFFFFF)
        )
        x ^= x >> np.uint64(30)
        x *= np.uint64(0xBF58476D1CE4E5B9)
        x ^= x >> np.uint64(27)
        x *= np.uint64(0x94D049BB133111EB)
        x ^= x >> np.uint64(31)
    return (x >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


@dataclass(frozen=True)
class Clusters:
    """Leaf clusters of a row: centres (s, l, height above ground), radii, owning tree index + 1."""

    s: FloatArray
    lat: FloatArray
    z: FloatArray
    radius: FloatArray
    owner: NDArray[np.int64]


class LeafGrid:
    """Leaf voxels of one row, indexed (s, l - l_row, z - ground), built in tiles along the row.

    A tile of :data:`TILE_VOXELS` voxels along the row is rasterised from the clusters that touch it
    the first time it is needed; a few tiles are kept, so memory does not grow with the drive. The
    gaps inside a cluster come from a hash of the global voxel index, so a voxel is the same
    whichever tile builds it.
    """

    def __init__(
        self,
        terrain: Terrain,
        l_row: float,
        s_lo: float,
        s_hi: float,
        z_max: float,
        clusters: Clusters,
        seed: int,
    ) -> None:
        self.l_row = l_row
        self.s0 = s_lo
        self.ns = round((s_hi - s_lo) / VOXEL_M)
        self.nl = round(2 * ROW_HALF_WIDTH_M / VOXEL_M)
        self.nz = round(z_max / VOXEL_M)
        s_centres = s_lo + VOXEL_M * (np.arange(self.ns, dtype=np.float64) + 0.5)
        self.ground = terrain.height_at(s_centres, np.full(self.ns, l_row))
        self.terrain = terrain
        order = np.argsort(clusters.s, kind="stable")
        self.clusters = Clusters(
            *(np.asarray(getattr(clusters, f))[order] for f in Clusters.__dataclass_fields__)
        )
        self._seed = seed
        self._tiles: OrderedDict[int, NDArray[np.int16]] = OrderedDict()
        self._side: dict[int, NDArray[np.int32]] = {}
        self._occ: dict[int, NDArray[np.bool_]] = {}
        self._span_key = (-1, -1)
        self._span = np.zeros(0, dtype=bool)
        self._last_t = -1
        self._last_grid = np.zeros((0, 0, 0), dtype=np.int16)
        self.n_tiles = -(-self.ns // TILE_VOXELS)

    def ground_at(self, s: FloatArray) -> FloatArray:
        """Exact ground height under the row's centre line."""
        return self.terrain.height_at(s, np.full(np.shape(s), self.l_row))

    def voxel_ground(self, s: FloatArray) -> FloatArray:
        """The ground height the voxel heights count from (per voxel slice along the row)."""
        i = np.floor((s - self.s0) * (1.0 / VOXEL_M)).astype(np.int64)
        np.maximum(i, 0, out=i)
        np.minimum(i, self.ns - 1, out=i)
        return self.ground.take(i)

    def tile(self, t: int) -> NDArray[np.int16]:
        """Owner array (TILE_VOXELS, nl, nz) of tile ``t``: tree index + 1, 0 where empty."""
        if t == self._last_t:
            return self._last_grid
        grid = self._tiles.get(t)
        if grid is not None:
            self._tiles.move_to_end(t)
            self._last_t, self._last_grid = t, grid
            return grid
        grid = np.zeros((TILE_VOXELS, self.nl, self.nz), dtype=np.int16)
        i0 = t * TILE_VOXELS
        s_a, s_b = self.s0 + i0 * VOXEL_M, self.s0 + (i0 + TILE_VOXELS) * VOXEL_M
        c = self.clusters
        lo_k, hi_k = np.searchsorted(c.s, [s_a - MAX_CLUSTER_RADIUS_M, s_b + MAX_CLUSTER_RADIUS_M])
        l0 = self.l_row - ROW_HALF_WIDTH_M
        # every cluster's voxel box at once, clipped to the tile
        centre = np.stack([c.s[lo_k:hi_k] - self.s0, c.lat[lo_k:hi_k] - l0, c.z[lo_k:hi_k]], -1)
        rad = c.radius[lo_k:hi_k, None]
        box_lo = np.maximum(np.floor((centre - rad) / VOXEL_M).astype(np.int64), [i0, 0, 0]).tolist()
        box_hi = np.minimum(
            np.ceil((centre + rad) / VOXEL_M).astype(np.int64), [i0 + TILE_VOXELS, self.nl, self.nz]
        ).tolist()
        for n, lo, hi in zip(range(lo_k, hi_k), box_lo, box_hi, strict=True):
            if hi[0] <= lo[0] or hi[1] <= lo[1] or hi[2] <= lo[2]:
                continue
            r = c.radius[n]
            ii, jj, kk = np.arange(lo[0], hi[0]), np.arange(lo[1], hi[1]), np.arange(lo[2], hi[2])
            gi = (ii + 0.5) * VOXEL_M + self.s0 - c.s[n]
            gj = (jj + 0.5) * VOXEL_M + l0 - c.lat[n]
            gk = (kk + 0.5) * VOXEL_M - c.z[n]
            d2 = gi[:, None, None] ** 2 + gj[None, :, None] ** 2 + gk[None, None, :] ** 2
            fill = _unit_hash(ii[:, None, None], jj[None, :, None], kk[None, None, :], self._seed)
            keep = (d2 <= r * r) & (fill < LEAF_FILL)
            block = grid[lo[0] - i0 : hi[0] - i0, lo[1] : hi[1], lo[2] : hi[2]]
            block[keep & (block == 0)] = c.owner[n]
        self._tiles[t] = grid
        side = (grid > 0).any(axis=1).astype(np.int32)  # side view: any leaf across the row
        sat = np.zeros((TILE_VOXELS + 1, self.nz + 1), dtype=np.int32)
        sat[1:, 1:] = side.cumsum(0).cumsum(1)
        self._side[t] = sat
        occ = np.zeros((TILE_VOXELS, self.nl + 2, self.nz + 2), dtype=bool)
        occ[:, 1:-1, 1:-1] = grid > 0
        self._occ[t] = occ.reshape(-1)
        if len(self._tiles) > MAX_TILES:
            old, _ = self._tiles.popitem(last=False)
            self._side.pop(old, None)
            self._occ.pop(old, None)
            self._span_key = (-1, -1)
        self._last_t, self._last_grid = t, grid
        return grid

    def side_view_empty(
        self,
        i_lo: NDArray[np.int64],
        i_hi: NDArray[np.int64],
        k_lo: NDArray[np.int64],
        k_hi: NDArray[np.int64],
    ) -> NDArray[np.bool_]:
        """True where the box [i_lo, i_hi] x [k_lo, k_hi] (voxels, inclusive) holds no leaf at any
        distance across the row: a ray whose path stays in it cannot hit. Boxes spanning two tiles
        are reported as not empty (conservative)."""
        out = np.zeros(len(i_lo), bool)
        i_lo = np.maximum(i_lo, 0)
        i_hi = np.minimum(i_hi, self.ns - 1)
        k_lo = np.minimum(np.maximum(k_lo, 0), self.nz)
        k_hi = np.minimum(np.maximum(k_hi, -1), self.nz - 1)
        outside = (i_hi < i_lo) | (k_hi < k_lo)
        out[outside] = True
        t = i_lo // TILE_VOXELS
        same = ~outside & (t == i_hi // TILE_VOXELS)
        in_one = np.flatnonzero(same)
        if len(in_one) == 0:
            return out
        t_in = t[in_one]
        t_first, t_last = int(t_in.min()), int(t_in.max())
        for tt in range(t_first, t_last + 1):
            sel = in_one if t_first == t_last else in_one[t_in == tt]
            if len(sel) == 0:
                continue
            if tt not in self._side:
                self.tile(tt)
            sat = self._side[tt]
            a0 = i_lo[sel] - tt * TILE_VOXELS
            a1 = i_hi[sel] - tt * TILE_VOXELS + 1
            b0, b1 = k_lo[sel], k_hi[sel] + 1
            flat, row = sat.reshape(-1), self.nz + 1
            a0 *= row
            a1 *= row
            count = flat.take(a1 + b1) - flat.take(a0 + b1) - flat.take(a1 + b0) + flat.take(a0 + b0)
            out[sel] = count == 0
        return out

    def occupied(self, s: FloatArray, lat: FloatArray, z: FloatArray) -> NDArray[np.bool_]:
        """Whether each point lies in a leaf voxel."""
        i = np.floor((s - self.s0) * (1.0 / VOXEL_M)).astype(np.int64)
        ic = np.clip(i, 0, self.ns - 1)
        j = np.floor((lat - self.l_row + ROW_HALF_WIDTH_M) * (1.0 / VOXEL_M)).astype(np.int64)
        k = np.floor((z - self.ground[ic]) * (1.0 / VOXEL_M)).astype(np.int64)
        return self.occupied_voxels(np.where(i == ic, i, -1), j, k)

    def occupied_voxels(
        self, i: NDArray[np.int64], j: NDArray[np.int64], k: NDArray[np.int64]
    ) -> NDArray[np.bool_]:
        """Whether global voxels (i along the row, j across, k up from the ground) hold leaves."""
        # one unsigned compare per axis also rejects negative indices
        ok = (i.view(np.uint64) < self.ns) & (j.view(np.uint64) < self.nl) & (k.view(np.uint64) < self.nz)
        out = np.zeros(len(i), bool)
        if len(i) == 0:
            return out
        i_min, i_max = int(i.min()), int(i.max())
        if i_min >= 0 and i_max < self.ns and i_min // TILE_VOXELS == i_max // TILE_VOXELS:
            tt = i_min // TILE_VOXELS  # the usual case: every point in one tile
            idx = ((i - tt * TILE_VOXELS) * self.nl + j) * self.nz + k
            return ok & (self.tile(tt).reshape(-1)[np.where(ok, idx, 0)] > 0)
        if not ok.any():
            return out
        t = i // TILE_VOXELS
        t_lo, t_hi = int(t[ok].min()), int(t[ok].max())
        for tt in range(t_lo, t_hi + 1):
            sel = ok & (t == tt) if t_hi > t_lo else ok
            flat = self.tile(tt).reshape(-1)
            idx = ((i[sel] - tt * TILE_VOXELS) * self.nl + j[sel]) * self.nz + k[sel]
            out[sel] = flat[idx] > 0
        return out

    def tile_span(self, i_lo: int, i_hi: int) -> tuple[int, int] | None:
        """The first and last tile holding voxel slices i_lo..i_hi, or None when the slices leave
        the row or span more than :data:`MAX_SPAN_TILES` tiles."""
        if i_lo < 0 or i_hi >= self.ns:
            return None
        t_lo, t_hi = i_lo // TILE_VOXELS, i_hi // TILE_VOXELS
        return (t_lo, t_hi) if t_hi - t_lo < MAX_SPAN_TILES else None

    def _span_occupancy(self, t_lo: int, t_hi: int) -> NDArray[np.bool_]:
        if self._span_key != (t_lo, t_hi):
            for t in range(t_lo, t_hi + 1):
                if t not in self._occ:
                    self.tile(t)
            parts = [self._occ[t] for t in range(t_lo, t_hi + 1)]
            self._span = parts[0] if len(parts) == 1 else np.concatenate(parts)
            self._span_key = (t_lo, t_hi)
        return self._span

    def occupied_in_span(
        self, span: tuple[int, int], fi: FloatArray, fj: FloatArray, fk: FloatArray
    ) -> NDArray[np.bool_]:
        """:meth:`occupied_voxels` for floored float indices whose i all lie in the tiles of
        ``span`` (:meth:`tile_span`); other entries give an unspecified answer.

        The tiles' occupancy carries a one-voxel empty border across the row and in height, so j
        and k are clamped onto it instead of range-checked. The arrays are overwritten.
        """
        flat = self._span_occupancy(*span)
        s_k = self.nz + 2
        s_j = (self.nl + 2) * s_k
        np.clip(fj, -1.0, float(self.nl), out=fj)
        np.clip(fk, -1.0, float(self.nz), out=fk)
        fi -= span[0] * TILE_VOXELS
        fi *= s_j
        fj *= s_k
        fi += fj
        fi += fk
        fi += s_k + 1  # the border offsets in j and k
        return flat.take(fi.astype(np.intp), mode="clip")

    def voxels_of(self, owner: int, s_lo: float, s_hi: float) -> FloatArray:
        """Row-frame centres (N, 3) of the voxels of tree ``owner - 1`` between s_lo and s_hi."""
        t_a = max(0, int((s_lo - self.s0) / VOXEL_M) // TILE_VOXELS)
        t_b = min(self.n_tiles - 1, int((s_hi - self.s0) / VOXEL_M) // TILE_VOXELS)
        parts = []
        for t in range(t_a, t_b + 1):
            i, j, k = np.nonzero(self.tile(t) == owner)
            i = i + t * TILE_VOXELS
            s = self.s0 + (i + 0.5) * VOXEL_M
            lat = self.l_row - ROW_HALF_WIDTH_M + (j + 0.5) * VOXEL_M
            z = self.ground[i] + (k + 0.5) * VOXEL_M
            parts.append(np.stack([s, lat, z], -1))
        return np.concatenate(parts) if parts else np.zeros((0, 3))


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
        parts: list[tuple[FloatArray, ...]] = []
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
            parts.append((cs, cl, cz, cr, np.full(n_clusters, tree.index + 1.0)))
        a = np.concatenate([np.stack(p, -1) for p in parts]) if parts else np.zeros((0, 5))
        clusters = Clusters(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4].astype(np.int64))
        return LeafGrid(self.terrain, l_row, -1.5, self.s_hi, z_max, clusters, self.config.seed * 7 + row_id)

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
