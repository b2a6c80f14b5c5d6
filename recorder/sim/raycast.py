"""Vectorised ray casting against the simulated orchard (row frame, unit directions).

Solids first: the ground height field (a plane guess, then Newton steps; the ground is straight
across the row, so the scan plane sees it almost planar), vertical cylinders (trunks, poles) and
the trellis wires (a beam-width test where the ray crosses the row's plane). Then leaves, only
for rays that cross a row's slab before their solid hit: Woodcock (delta) tracking through the leaf
voxels, with exponential free paths at the leaf extinction coefficient, accepting a tentative
collision where the voxel holds leaves. A leaf hit may be partial; the beam then goes on and can
make a second return (for last and dual return modes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from recorder.sim.world import ROW_HALF_WIDTH_M, VOXEL_M, WIRE_RADIUS_M, LeafGrid, Orchard

FloatArray = NDArray[np.float64]
LEAF_EXTINCTION_PER_M = 5.0
PARTIAL_LEAF_RATE = 0.35
MIN_RETURN_SEPARATION_M = 0.6
MAX_WOODCOCK_STEPS = 40

NONE, GROUND, TRUNK, POLE, WIRE, LEAF = 0, 1, 2, 3, 4, 5
MATERIAL_NAMES = {NONE: "none", GROUND: "ground", TRUNK: "trunk", POLE: "pole", WIRE: "wire", LEAF: "leaf"}
REFLECTIVITY = {GROUND: 14.0, TRUNK: 24.0, POLE: 55.0, WIRE: 85.0, LEAF: 38.0}


@dataclass(frozen=True)
class Hits:
    """First and second returns of each ray: distance (inf = none), material, relative energy."""

    t1: FloatArray
    m1: NDArray[np.uint8]
    e1: FloatArray
    t2: FloatArray
    m2: NDArray[np.uint8]
    e2: FloatArray


Components = tuple[FloatArray, FloatArray, FloatArray]
#: Extra bracketed Newton steps for the few rays (far, grazing, over a curved slope) not yet on the
#: ground after two: bisection halves a 150 m bracket to 1e-5 m in under 24 steps.
GROUND_SLOW_STEPS = 24


def _ground(orchard: Orchard, o: Components, d: Components, max_range: float, group: int) -> FloatArray:
    """Distance to the ground (grass top) along each ray, inf where it does not come down."""
    terrain = orchard.terrain
    ox, oy, oz = o
    dx, dy, dz = d
    n = len(ox)
    if group > 1 and n % group == 0:
        # the rays of one firing sequence share their origin to a few cm: one tangent plane each
        gx, gy = ox[::group], oy[::group]
        hg, hsg, hlg = (v[:, None] for v in terrain.height_and_slope(gx, gy))
        shape = (n // group, group)
        plane = hg + hsg * (ox.reshape(shape) - gx[:, None]) + hlg * (oy.reshape(shape) - gy[:, None])
        h0 = plane.reshape(-1)
        hs = np.broadcast_to(hsg, shape).reshape(-1)
        hl = np.broadcast_to(hlg, shape).reshape(-1)
    else:
        h0, hs, hl = terrain.height_and_slope(ox, oy)
    denom = hs * dx + hl * dy - dz
    idx = np.nonzero(denom > 1e-6)[0]
    tt = (oz[idx] - h0[idx]) / denom[idx]
    keep = (tt > 0) & (tt < max_range * 1.5)
    idx, tt = idx[keep], tt[keep]
    ax, ay, az = ox[idx], oy[idx], oz[idx]
    bx, by, bz = dx[idx], dy[idx], dz[idx]
    # Safeguarded Newton: [lo, hi] brackets the crossing (above the ground at lo, below at hi);
    # a step leaving the bracket bisects it instead, so a curved slope cannot make it cycle.
    lo = np.zeros_like(tt)
    hi = np.full_like(tt, max_range * 1.5)
    f = np.zeros_like(tt)
    for _ in range(2):
        h, dhs, dhl = terrain.height_and_slope(ax + tt * bx, ay + tt * by)
        f = az + tt * bz - h
        fp = np.minimum(bz - dhs * bx - dhl * by, -1e-6)
        tt = _bracketed_step(tt, f, fp, lo, hi)
    slow = np.nonzero(np.abs(f) >= 1e-5)[0]
    # far, grazing rays: more steps for those only, on compacted copies
    sx, sy, sz, ex, ey, ez, ts, ls, hs_ = (v[slow] for v in (ax, ay, az, bx, by, bz, tt, lo, hi))
    for _ in range(GROUND_SLOW_STEPS):
        if len(slow) == 0:
            break
        h, dhs, dhl = terrain.height_and_slope(sx + ts * ex, sy + ts * ey)
        fs = sz + ts * ez - h
        fp = np.minimum(ez - dhs * ex - dhl * ey, -1e-6)
        step = _bracketed_step(ts, fs, fp, ls, hs_)
        f[slow] = fs
        tt[slow] = step
        go_on = np.abs(fs) >= 1e-5
        slow = slow[go_on]
        sx, sy, sz, ex, ey, ez, ts, ls, hs_ = (v[go_on] for v in (sx, sy, sz, ex, ey, ez, step, ls, hs_))
    good = (np.abs(f) < 2e-4) & (tt > 0)
    out = np.full(n, np.inf)
    gi, tg = idx[good], tt[good]
    if orchard.config.grass_height_m > 0 and len(gi):
        # grass: the beam stops at the grass top, moved back along the ray
        gh = orchard.grass_height(ax[good] + tg * bx[good], ay[good] + tg * by[good])
        tg = tg - np.minimum(gh / np.maximum(-bz[good], 0.05), 0.5)
    out[gi] = tg
    return out


def _bracketed_step(
    t: FloatArray, f: FloatArray, fp: FloatArray, lo: FloatArray, hi: FloatArray
) -> FloatArray:
    """One Newton step on ``f(t) = 0`` kept inside the bracket, which it narrows in place."""
    above = f > 0
    np.copyto(lo, t, where=above)
    np.copyto(hi, t, where=~above)
    nt = t - f / fp
    return np.where((nt > lo) & (nt < hi), nt, 0.5 * (lo + hi))


def _take(c: Components, idx: NDArray[np.int64]) -> Components:
    return c[0][idx], c[1][idx], c[2][idx]


def _cylinders(
    orchard: Orchard, o: Components, d: Components, t_in: FloatArray, t_out: FloatArray, l_row: float
) -> tuple[FloatArray, NDArray[np.uint8]]:
    """Nearest trunk or pole hit of rays crossing a row's slab over [t_in, t_out]."""
    cyl = orchard.cylinders
    ox, oy, oz = o
    dx, dy, dz = d
    n = len(ox)
    best = np.full(n, np.inf)
    mat = np.zeros(n, np.uint8)
    if n == 0:
        return best, mat
    s_a, s_b = ox + t_in * dx, ox + t_out * dx
    lo, hi = np.minimum(s_a, s_b), np.maximum(s_a, s_b)
    in_row = np.abs(cyl.lat - l_row) < ROW_HALF_WIDTH_M
    sel = np.nonzero(in_row & (cyl.s > lo.min() - 0.2) & (cyl.s < hi.max() + 0.2))[0]
    for k in sel.tolist():
        r = cyl.radius[k]
        cand = np.nonzero((lo - r <= cyl.s[k]) & (hi + r >= cyl.s[k]))[0]
        if len(cand) == 0:
            continue
        cx, cy = dx[cand], dy[cand]
        es, el = ox[cand] - cyl.s[k], oy[cand] - cyl.lat[k]
        a2 = cx * cx + cy * cy
        b2 = es * cx + el * cy
        disc = b2 * b2 - a2 * (es * es + el * el - r * r)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-b2 - np.sqrt(disc)) / a2
        z = oz[cand] + t * dz[cand]
        hit = (disc > 0) & (t > 0) & (z >= cyl.z_lo[k]) & (z <= cyl.z_hi[k]) & (t < best[cand])
        best[cand[hit]] = t[hit]
        mat[cand[hit]] = cyl.material[k]
    return best, mat


def _wires(
    orchard: Orchard, grid: LeafGrid, o: Components, d: Components, rng: np.random.Generator
) -> FloatArray:
    """Trellis wire hits: where the ray crosses the row's plane within a beam radius of a wire."""
    ox, oy, oz = o
    dx, dy, dz = d
    n = len(ox)
    out = np.full(n, np.inf)
    heights = orchard.config.wire_heights_m
    if not heights or n == 0:
        return out
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (grid.l_row - oy) / dy
    ok = np.isfinite(t) & (t > 0) & (t < 1e3)
    t = np.where(ok, t, 0.0)
    s = ox + t * dx
    z = oz + t * dz - grid.ground_at(s)
    s_lo, s_hi = orchard.wire_span
    beam = 0.0045 + 0.0015 * np.abs(t)
    ok &= (s > s_lo) & (s < s_hi)
    near = np.zeros(n, bool)
    for h in heights:
        near |= np.abs(z - h) < WIRE_RADIUS_M + beam
    hit = ok & near & (rng.random(n) < 0.7)
    out[hit] = t[hit]
    return out


def _slab(
    grid: LeafGrid,
    o: Components,
    d: Components,
    inv_dl: FloatArray | None = None,
    t_limit: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """[t_in, t_out) of each ray inside the row's slab and its leaf layer (empty: t_in >= t_out).

    With ``t_limit``, rays entering the slab at or beyond it (already stopped, e.g. by the
    ground) keep the slab's own interval, unclipped: callers only use rays with t_in < t_limit.
    """
    ox, oy, oz = o
    dx, dy, dz = d
    if inv_dl is None:
        with np.errstate(divide="ignore", over="ignore"):
            inv_dl = 1.0 / dy
    rel = grid.l_row - oy
    # a ray parallel to the row gives +-inf here (never nan: its origin is never on a slab face)
    with np.errstate(over="ignore", invalid="ignore"):
        t_a = (rel - ROW_HALF_WIDTH_M) * inv_dl
        t_b = (rel + ROW_HALF_WIDTH_M) * inv_dl
    t_in = np.maximum(np.minimum(t_a, t_b), 0.0)
    t_out = np.minimum(np.maximum(t_a, t_b), 1e3)
    # clip to the leaf layer: height above the row's ground is close to linear along the ray
    crossing = t_in < t_out
    if t_limit is not None:
        crossing &= t_in < t_limit
    idx = np.nonzero(crossing)[0]
    if len(idx):
        ta, tb = t_in[idx], t_out[idx]
        sx, sz, ex, ez = ox[idx], oz[idx], dx[idx], dz[idx]
        za = sz + ta * ez - grid.voxel_ground(sx + ta * ex)
        zb = sz + tb * ez - grid.voxel_ground(sx + tb * ex)
        top = grid.nz * VOXEL_M
        dzz = zb - za
        dzz = np.where(np.abs(dzz) > 1e-9, dzz, 1e-9)  # level rays: u far outside [0, 1] unless inside
        u0 = -za / dzz
        u1 = (top - za) / dzz
        lo = np.minimum(np.maximum(np.minimum(u0, u1), 0.0), 1.0)
        hi = np.minimum(np.maximum(np.maximum(u0, u1), 0.0), 1.0)
        margin = 0.03
        span = tb - ta
        empty = hi <= lo
        t_in[idx] = np.where(empty, np.inf, np.maximum(ta + lo * span - margin, ta))
        t_out[idx] = np.where(empty, -np.inf, np.minimum(ta + hi * span + margin, tb))
    return t_in, t_out


def _woodcock(
    grid: LeafGrid,
    o: Components,
    d: Components,
    t_in: FloatArray,
    t_out: FloatArray,
    rng: np.random.Generator,
    rays: NDArray[np.int64] | None = None,
) -> FloatArray:
    """Distance of the first leaf collision in [t_in, t_out) (inf if the beam passes).

    ``rays``: the entries of ``o`` and ``d`` that ``t_in``/``t_out`` refer to (default: all), so a
    caller's subset is gathered once. Inside a row's slab a ray is short and the ground under the
    row nearly straight, so the voxel coordinates are linear in the distance along the ray: each
    step is three multiply-adds.
    """
    n = len(t_in)
    out = np.full(n, np.inf)
    active = np.nonzero(t_in < t_out)[0]
    if len(active) == 0:
        return out
    inv = 1.0 / VOXEL_M
    src = active if rays is None else rays[active]
    (ax, ay, az), (bx, by, bz) = _take(o, src), _take(d, src)
    ta, tb = t_in[active], t_out[active]
    g_a = grid.voxel_ground(ax + ta * bx)
    g_b = grid.voxel_ground(ax + tb * bx)
    slope = (g_b - g_a) / np.maximum(tb - ta, 1e-9)
    # voxel coordinate = c0 + c1 * t for s, l and height above the row's ground
    i0 = (ax - grid.s0) * inv
    i1 = bx * inv
    k0 = (az - g_a + slope * ta) * inv
    k1 = (bz - slope) * inv
    # exact culling: rays whose side-view box over [t_in, t_out] holds no leaf cannot hit
    ia, ib = np.floor(i0 + i1 * ta), np.floor(i0 + i1 * tb)
    ka, kb = np.floor(k0 + k1 * ta), np.floor(k0 + k1 * tb)
    i_first, i_last = np.minimum(ia, ib).astype(np.int64), np.maximum(ia, ib).astype(np.int64)
    empty = grid.side_view_empty(
        i_first - 1,
        i_last + 1,
        np.minimum(ka, kb).astype(np.int64) - 1,
        np.maximum(ka, kb).astype(np.int64) + 1,
    )
    if empty.any():
        keep = ~empty
        active, ta, tb = active[keep], ta[keep], tb[keep]
        i0, i1, k0, k1 = i0[keep], i1[keep], k0[keep], k1[keep]
        ay, by, i_first, i_last = ay[keep], by[keep], i_first[keep], i_last[keep]
    j0 = (ay - grid.l_row + ROW_HALF_WIDTH_M) * inv
    j1 = by * inv
    # i(t) is monotonic in t, so a live sample's slice lies between the slices at ta and tb
    span = grid.tile_span(int(i_first.min()), int(i_last.max())) if len(active) else None
    t = ta.copy()
    live = np.ones(len(active), bool)
    for _ in range(MAX_WOODCOCK_STEPS):
        t += rng.exponential(1.0 / LEAF_EXTINCTION_PER_M, len(active))
        live &= t < tb
        fi = i1 * t
        fi += i0
        fj = j1 * t
        fj += j0
        fk = k1 * t
        fk += k0
        np.floor(fi, out=fi)
        np.floor(fj, out=fj)
        np.floor(fk, out=fk)
        if span is not None:
            occ = grid.occupied_in_span(span, fi, fj, fk)
        else:
            occ = grid.occupied_voxels(fi.astype(np.int64), fj.astype(np.int64), fk.astype(np.int64))
        occ &= live
        hit = np.flatnonzero(occ)
        out[active[hit]] = t[hit]
        live ^= occ
        n_live = int(np.count_nonzero(live))
        if n_live == 0:
            break
        if n_live < 0.6 * len(active):  # compact now and then, not every step
            active, t, tb = active[live], t[live], tb[live]
            i0, i1, j0, j1, k0, k1 = i0[live], i1[live], j0[live], j1[live], k0[live], k1[live]
            live = np.ones(len(active), bool)
    return out


def cast(
    orchard: Orchard, o: FloatArray, d: FloatArray, rng: np.random.Generator, max_range: float, group: int = 1
) -> Hits:
    """Cast rays from origins ``o`` along unit directions ``d`` (row frame, (N, 3)).

    ``group``: consecutive rays that share (nearly) one origin, e.g. the 16 lasers of a firing.
    """
    o3 = (np.ascontiguousarray(o[:, 0]), np.ascontiguousarray(o[:, 1]), np.ascontiguousarray(o[:, 2]))
    d3 = (np.ascontiguousarray(d[:, 0]), np.ascontiguousarray(d[:, 1]), np.ascontiguousarray(d[:, 2]))
    return cast_components(orchard, o3, d3, rng, max_range, group)


def cast_components(
    orchard: Orchard,
    o3: Components,
    d3: Components,
    rng: np.random.Generator,
    max_range: float,
    group: int = 1,
) -> Hits:
    """:func:`cast` on contiguous (x, y, z) component arrays (what the LiDAR model produces)."""
    n = len(o3[0])
    t_solid = _ground(orchard, o3, d3, max_range, group)
    m_solid = np.where(np.isfinite(t_solid), GROUND, NONE).astype(np.uint8)
    leaf_t = np.full(n, np.inf)
    grids = (orchard.target_leaves, orchard.neighbour_leaves)
    with np.errstate(divide="ignore", over="ignore"):
        inv_dl = 1.0 / d3[1]
    slabs = [_slab(g, o3, d3, inv_dl, t_limit=t_solid) for g in grids]
    reaching = []  # rays that reach each slab before a solid (t_solid only shrinks from here)
    for g, (t_in, t_out) in zip(grids, slabs, strict=True):
        ci = np.nonzero((t_in < t_out) & (t_in < t_solid))[0]
        reaching.append(ci)
        if len(ci) == 0:
            continue
        oc, dc = _take(o3, ci), _take(d3, ci)
        tc, mc = _cylinders(orchard, oc, dc, t_in[ci], t_out[ci], g.l_row)
        tw = _wires(orchard, g, oc, dc, rng)
        closer = tw < tc
        tc = np.where(closer, tw, tc)
        mc = np.where(closer, WIRE, mc).astype(np.uint8)
        closer = tc < t_solid[ci]
        t_solid[ci] = np.where(closer, tc, t_solid[ci])
        m_solid[ci] = np.where(closer, mc, m_solid[ci])
    for g, (t_in, t_out), before in zip(grids, slabs, reaching, strict=True):
        ci = before[t_in[before] < t_solid[before]]
        if len(ci) == 0:
            continue
        tl = _woodcock(g, o3, d3, t_in[ci], np.minimum(t_out[ci], t_solid[ci]), rng, rays=ci)
        leaf_t[ci] = np.minimum(leaf_t[ci], tl)
    first_leaf = leaf_t < t_solid
    t1 = np.where(first_leaf, leaf_t, t_solid)
    m1 = np.where(first_leaf, LEAF, m_solid).astype(np.uint8)
    e1 = np.ones(n)
    t2 = np.full(n, np.inf)
    m2 = np.zeros(n, np.uint8)
    e2 = np.zeros(n)
    partial = np.nonzero(first_leaf & (rng.random(n) < PARTIAL_LEAF_RATE))[0]
    if len(partial):
        frac = rng.uniform(0.2, 0.7, len(partial))
        e1[partial] = frac
        start = t1[partial] + MIN_RETURN_SEPARATION_M
        end = t_solid[partial]
        best = np.full(len(partial), np.inf)
        op, dp = _take(o3, partial), _take(d3, partial)
        for g in grids:
            _, t_out = _slab(g, op, dp)
            best = np.minimum(best, _woodcock(g, op, dp, start, np.minimum(t_out, end), rng))
        second_leaf = best < end
        t_second = np.where(second_leaf, best, end)
        valid = np.isfinite(t_second) & (t_second >= start)
        t2[partial] = np.where(valid, t_second, np.inf)
        m2[partial] = np.where(valid, np.where(second_leaf, LEAF, m_solid[partial]), NONE)
        e2[partial] = np.where(valid, 1.0 - frac, 0.0)
    return Hits(t1, m1, e1, t2, m2, e2)
