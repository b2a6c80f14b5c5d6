"""Boundary (MATLAB boundary() semantics), thinning tolerance, and the off-target area."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from canopycorr.boundary import (
    Triangulation,
    alpha_shape,
    boundary_polygon,
    delaunay,
    offtarget,
    thin_points,
)
from canopycorr.errors import ConfigError, EmptyCloudError, InvalidPointsError


def _l_shape(n: int, seed: int) -> np.ndarray:
    """Uniform points in [0, 2]^2 minus the notch (1, 2] x (1, 2]: an L of area 3."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, 2.0, (n, 2))
    return p[~((p[:, 0] > 1.0) & (p[:, 1] > 1.0))]


def _c_shape(n: int, seed: int) -> np.ndarray:
    """Uniform points in [0, 3] x [0, 3] minus the slot (1, 3] x (1, 2): a C of area 7."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.0, 3.0, (n, 2))
    return p[~((p[:, 0] > 1.0) & (p[:, 1] > 1.0) & (p[:, 1] < 2.0))]


def _canopy_xz(n: int, seed: int) -> np.ndarray:
    """A spindle-shaped canopy silhouette on x-z (dense, no stray points)."""
    rng = np.random.default_rng(seed)
    h = rng.uniform(0.4, 3.5, n)
    x = 0.6 * (1.0 - h / 4.0) * np.sqrt(rng.uniform(0.0, 1.0, n)) * rng.choice([-1.0, 1.0], n)
    return np.c_[x, -1.7 + h]


points_2d = st.integers(0, 2**16).map(lambda s: np.random.default_rng(s).normal(size=(40, 2)))


def _opposite(simplices: np.ndarray, neighbors: np.ndarray) -> dict[tuple[int, ...], object]:
    """{(triangle's sorted vertices..., vertex): the sorted vertices of the triangle opposite it}."""
    keys = [tuple(sorted(t)) for t in simplices.tolist()]
    return {
        (*keys[t], int(simplices[t, k])): (keys[n] if n >= 0 else None)
        for t in range(len(keys))
        for k, n in enumerate(neighbors[t].tolist())
    }


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**16), st.integers(3, 400))
def test_delaunay_has_the_triangles_and_neighbours_of_scipys(seed: int, n: int) -> None:
    # Random points: the Delaunay triangulation is unique, so CDT and qhull must agree exactly.
    p = np.random.default_rng(seed).normal(size=(n, 2))
    ours, ref = delaunay(p), Delaunay(p)
    assert isinstance(ours, Triangulation)
    assert ours.simplices.shape == ref.simplices.shape
    assert _opposite(ours.simplices, ours.neighbors) == _opposite(ref.simplices, ref.neighbors)


def test_delaunay_triangulates_duplicates_once() -> None:
    rng = np.random.default_rng(5)
    p = rng.normal(size=(200, 2))
    order = rng.permutation(250)
    q = np.r_[p, p[:50]][order]  # 50 exact duplicates, interleaved
    tri = delaunay(q)
    used = np.unique(tri.simplices)
    assert used.size == 200
    _, first = np.unique(q, axis=0, return_index=True)
    assert np.array_equal(used, np.sort(first))  # the first of each pair is the one used
    as_coords = {tuple(sorted(map(tuple, q[t]))) for t in tri.simplices.tolist()}
    assert as_coords == {tuple(sorted(map(tuple, p[t]))) for t in delaunay(p).simplices.tolist()}
    same = shapely.normalize(shapely.Polygon(boundary_polygon(q)))
    assert shapely.equals_exact(same, shapely.normalize(shapely.Polygon(boundary_polygon(p))), 0.0)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**16), st.integers(3, 200), st.integers(1, 60))
def test_duplicates_keep_scipys_neighbours_of_the_distinct_points(seed: int, n: int, n_dup: int) -> None:
    # The renumbering after CDT (super-triangle dropped, duplicates mapped back) on every
    # triangle and neighbour, against qhull on the distinct points.
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 2))
    q = np.r_[p, p[rng.integers(0, n, n_dup)]][rng.permutation(n + n_dup)]
    ours, ref = delaunay(q), Delaunay(p)
    p_row = {tuple(v): k for k, v in enumerate(p.tolist())}  # q's rows named by p's
    q_to_p = np.array([p_row[tuple(v)] for v in q.tolist()])
    assert _opposite(q_to_p[ours.simplices], ours.neighbors) == _opposite(ref.simplices, ref.neighbors)


def test_a_hull_sliver_flat_to_rounding_never_joins_the_shape() -> None:
    # Three returns on one vertical line but for one ulp: exact predicates make them a triangle
    # (CDT keeps it; qhull drops it). Its circumradius (~1e15) is rounding noise: infinite here,
    # so it neither enters the alpha spectrum nor shifts the rank of the chosen alpha.
    rng = np.random.default_rng(3)
    edge = np.array([[-0.7, 0.0], [np.nextafter(-0.7, 0.0), 0.5], [-0.7, 1.0]])  # middle one ulp in
    p = np.r_[rng.uniform([-0.69, 0.0], [0.3, 1.0], (300, 2)), edge]
    shape = alpha_shape(p)
    at = [k for k, t in enumerate(shape.triangulation.simplices.tolist()) if set(t) == {300, 301, 302}]
    assert len(at) == 1
    assert np.isinf(shape.radii[at[0]]) and np.isfinite(np.delete(shape.radii, at[0])).all()
    assert shape.spectrum.max() < 1e4  # thin triangles of the random hull stay; 1e15 does not


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_shrink_zero_is_the_convex_hull(seed: int) -> None:
    p = np.random.default_rng(seed).normal(size=(500, 2)) * [0.5, 1.5]
    poly = shapely.Polygon(boundary_polygon(p, 0.0))
    hull = shapely.convex_hull(shapely.multipoints(p))
    assert poly.symmetric_difference(hull).area < 1e-12
    assert poly.area == pytest.approx(hull.area, rel=1e-12)


def test_shrink_one_excludes_the_notch_of_an_l() -> None:
    p = _l_shape(3000, 0)
    tight = shapely.Polygon(boundary_polygon(p, 1.0))
    hull = shapely.Polygon(boundary_polygon(p, 0.0))
    notch = shapely.Point(1.3, 1.3)  # inside the hull (x + z < 3), inside the notch
    assert hull.contains(notch)
    assert not tight.contains(notch)
    assert tight.intersection(shapely.box(1.1, 1.1, 2.0, 2.0)).area < 0.01
    assert tight.area == pytest.approx(3.0, rel=0.08)
    assert hull.area == pytest.approx(3.5, rel=0.04)


def test_shrink_one_and_default_open_the_slot_of_a_c() -> None:
    p = _c_shape(6000, 1)
    slot = shapely.box(1.3, 1.15, 3.0, 1.85)
    for s in (1.0, 0.5):
        poly = shapely.Polygon(boundary_polygon(p, s))
        assert poly.intersection(slot).area < 0.05 * slot.area, s
        assert poly.area == pytest.approx(7.0, rel=0.08)
    assert shapely.Polygon(boundary_polygon(p, 0.0)).contains(shapely.Point(2.5, 1.5))


def test_polygon_is_a_valid_counter_clockwise_open_ring() -> None:
    v = boundary_polygon(_l_shape(800, 2))
    assert v.ndim == 2 and v.shape[1] == 2 and v.shape[0] >= 6
    assert not np.array_equal(v[0], v[-1])
    ring = shapely.LinearRing(v)
    assert ring.is_ccw
    assert shapely.Polygon(v).is_valid


def _brute_force_critical_alpha(p: np.ndarray) -> float:
    """Smallest spectrum alpha whose triangle union is one polygon touching every point (shapely)."""
    shape = alpha_shape(p)
    tri = shape.triangulation.simplices
    pts = shapely.points(p)
    for alpha in shape.spectrum:
        union = shapely.union_all(shapely.polygons(p[tri[shape.radii <= alpha]]))
        if isinstance(union, shapely.Polygon) and shapely.intersects(union.buffer(1e-9), pts).all():
            return float(alpha)
    raise AssertionError("no single-region alpha")


@settings(max_examples=15, deadline=None)
@given(p=points_2d)
def test_critical_alpha_matches_brute_force_union(p: np.ndarray) -> None:
    assert alpha_shape(p).critical_alpha == pytest.approx(_brute_force_critical_alpha(p), rel=1e-12)


@settings(max_examples=25, deadline=None)
@given(p=points_2d, s1=st.floats(0.0, 1.0), s2=st.floats(0.0, 1.0))
def test_shrink_is_monotone_and_every_point_is_enclosed(p: np.ndarray, s1: float, s2: float) -> None:
    lo, hi = sorted((s1, s2))
    loose, tight = shapely.Polygon(boundary_polygon(p, lo)), shapely.Polygon(boundary_polygon(p, hi))
    assert tight.difference(loose).area < 1e-9  # more shrink never grows the outline
    assert shapely.intersects(tight.buffer(1e-9), shapely.points(p)).all()
    shape = alpha_shape(p)
    assert shape.alpha_for_shrink(1.0) == shape.critical_alpha
    assert shape.alpha_for_shrink(0.0) == shape.spectrum[-1]


@settings(max_examples=20, deadline=None)
@given(p=points_2d, dx=st.floats(-100, 100), dz=st.floats(-100, 100))
def test_boundary_moves_with_the_points(p: np.ndarray, dx: float, dz: float) -> None:
    a = shapely.Polygon(boundary_polygon(p))
    b = shapely.Polygon(boundary_polygon(p + np.array([dx, dz])))
    assert b.area == pytest.approx(a.area, rel=1e-6)
    moved = shapely.affinity.translate(a, dx, dz)
    assert moved.symmetric_difference(b).area < 1e-6 * a.area


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("shrink", [0.0, 0.5])
def test_thinned_boundary_is_within_two_percent_of_the_full_one(seed: int, shrink: float) -> None:
    p = _canopy_xz(10_000, seed)
    thinned = thin_points(p, 0.04)
    assert thinned.shape[0] < 0.3 * p.shape[0]
    full = shapely.Polygon(boundary_polygon(p, shrink))
    fast = shapely.Polygon(boundary_polygon(p, shrink, thin_cell_m=0.04))
    # Stated tolerance: the outlines differ by at most 2% of the area (symmetric difference).
    assert full.symmetric_difference(fast).area <= 0.02 * full.area


def test_thinning_keeps_one_outermost_point_per_cell() -> None:
    p = np.array([[0.01, 0.01], [0.02, 0.03], [0.5, 0.5], [0.51, 0.52], [0.9, 0.9]])
    t = thin_points(p, 0.1)
    assert t.shape == (3, 2)
    centroid = p.mean(axis=0)
    cells = {tuple(np.floor(q / 0.1).astype(int)) for q in p}
    assert {tuple(np.floor(q / 0.1).astype(int)) for q in t} == cells
    for q in t:
        same = p[(np.floor(p / 0.1) == np.floor(q / 0.1)).all(axis=1)]
        assert np.linalg.norm(q - centroid) == pytest.approx(np.linalg.norm(same - centroid, axis=1).max())


def test_offtarget_identical_is_zero_and_shifted_squares_are_exact() -> None:
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    same = offtarget(square, square)
    assert same.offtarget_pct == 0.0
    assert same.area_scanned_m2 == same.area_corrected_m2 == same.area_intersection_m2 == 1.0
    shifted = offtarget(square, square + np.array([0.25, 0.0]))
    assert shifted.area_intersection_m2 == pytest.approx(0.75, abs=1e-15)
    assert shifted.offtarget_pct == pytest.approx(25.0, abs=1e-12)
    diagonal = offtarget(2 * square, 2 * square + np.array([0.5, 0.5]))  # A_s = 4, A_i = 1.5 * 1.5
    assert diagonal.offtarget_pct == pytest.approx((4.0 - 2.25) / 4.0 * 100.0, abs=1e-12)
    apart = offtarget(square, square + np.array([3.0, 0.0]))
    assert apart.offtarget_pct == 100.0


@settings(max_examples=40, deadline=None)
@given(p=points_2d, q=points_2d)
def test_offtarget_is_a_percentage(p: np.ndarray, q: np.ndarray) -> None:
    a, b = boundary_polygon(p), boundary_polygon(q * 1.3 + 0.4)
    result = offtarget(a, b)
    assert 0.0 <= result.offtarget_pct <= 100.0
    assert result.area_intersection_m2 <= min(result.area_scanned_m2, result.area_corrected_m2) + 1e-12
    assert result.offtarget_pct == pytest.approx(
        (result.area_scanned_m2 - result.area_intersection_m2) / result.area_scanned_m2 * 100.0
    )


def test_bad_input_names_the_problem() -> None:
    with pytest.raises(InvalidPointsError, match="collinear or coincident"):
        delaunay(np.zeros((3, 2)))  # three copies of one point: one distinct point
    with pytest.raises(InvalidPointsError, match="first at row 1"):
        delaunay(np.array([[0.0, 0.0], [np.nan, 1.0], [1.0, 0.0]]))
    with pytest.raises(InvalidPointsError, match="collinear"):
        boundary_polygon(np.c_[np.arange(10.0), 2 * np.arange(10.0)])
    with pytest.raises(EmptyCloudError, match="at least 3"):
        boundary_polygon(np.zeros((2, 2)))
    with pytest.raises(InvalidPointsError, match="row 1"):
        boundary_polygon(np.array([[0.0, 0.0], [np.inf, 1.0], [1.0, 0.0]]))
    with pytest.raises(ConfigError, match="shrink"):
        boundary_polygon(np.eye(3)[:, :2], 1.5)
    with pytest.raises(EmptyCloudError, match="no area"):
        offtarget(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), np.eye(3)[:, :2])
    with pytest.raises(InvalidPointsError, match="corrected_poly"):
        offtarget(np.eye(3)[:, :2], np.zeros((3, 3)))


@pytest.mark.realdata
def test_thinned_boundary_of_a_real_vlp16_scan(real_scan: np.ndarray) -> None:
    # A real scan: points on 16 beam cones, dense along each beam and sparse across beams.
    xz = real_scan[:, [0, 2]]
    assert xz.shape == (14_831, 2)
    thinned = thin_points(xz, 0.04)
    assert thinned.shape[0] < 0.25 * xz.shape[0]
    for shrink in (0.5, 1.0):
        full = shapely.Polygon(boundary_polygon(xz, shrink))
        fast = shapely.Polygon(boundary_polygon(xz, shrink, thin_cell_m=0.04))
        assert full.is_valid and fast.is_valid
        assert full.symmetric_difference(fast).area <= 0.02 * full.area
        assert shapely.intersects(full.buffer(1e-9), shapely.points(xz)).all()


def test_alpha_spectrum_matches_matlabs_documented_example() -> None:
    # MATLAB's alphaSpectrum reference example: two discs of 5 rings x 24 points plus a centre, 15 apart.
    # Its plots are titled with alphaspec(1), (9), (17) = 52.5066, 7.3917, 3.2274 (descending order).
    th = np.arange(1, 25) * np.pi / 12
    ring_x = np.r_[(np.cos(th)[:, None] * np.arange(1, 6)).ravel(order="F"), 0.0]
    ring_y = np.r_[(np.sin(th)[:, None] * np.arange(1, 6)).ravel(order="F"), 0.0]
    p = np.c_[np.r_[ring_x, ring_x + 15.0], np.r_[ring_y, ring_y]]
    shape = alpha_shape(p)
    descending = shape.spectrum[::-1]
    assert descending[[0, 8, 16]] == pytest.approx([52.5066, 7.3917, 3.2274], abs=5e-5)
    # One region needs the bridge between the discs (5 apart), far above the rings' own triangles.
    assert 2.5 <= shape.critical_alpha < 3.2274
    bridge = shapely.Polygon(boundary_polygon(p, 1.0))
    assert bridge.contains(shapely.Point(7.5, 0.0))
    assert not bridge.contains(shapely.Point(7.5, 4.5))
