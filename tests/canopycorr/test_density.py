"""Density maps: exact counts, snapped shared grid, total invariance, observed vs empty cells."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from canopycorr.density import (
    CELL_SIZE_M,
    DensityGrid,
    count_difference,
    density_map,
    observed_cells,
    shared_grid,
)
from canopycorr.errors import ConfigError, EmptyCloudError, InvalidPointsError

cloud = arrays(
    np.float64,
    st.tuples(st.integers(1, 200), st.just(3)),
    elements=st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False),
)


def test_cell_size_is_the_studys() -> None:
    assert CELL_SIZE_M == (0.15, 0.19)
    assert DensityGrid((0, 0), (1, 1)).cell_area_m2 == pytest.approx(0.0285)


def test_hand_placed_points_land_in_their_cells() -> None:
    pts = np.array(
        [
            [0.01, 9.0, 0.01],  # cell x [0, 0.15), z [0, 0.19)
            [0.14, -3.0, 0.18],  # same cell; y is ignored
            [0.16, 0.0, 0.01],  # next cell in x
            [-0.01, 0.0, 0.20],  # x cell -1, z cell 1
            [0.31, 0.0, 0.39],  # x cell 2, z cell 2
        ]
    )
    grid = shared_grid(pts)
    assert grid.index_origin == (-1, 0)
    assert grid.origin == pytest.approx((-0.15, 0.0))
    assert grid.shape == (3, 4)  # z cells 0..2, x cells -1..2
    dm = density_map(pts, grid)
    expected = np.zeros((3, 4), dtype=np.int64)
    expected[0, 1] = 2
    expected[0, 2] = 1
    expected[1, 0] = 1
    expected[2, 3] = 1
    np.testing.assert_array_equal(dm.counts, expected)
    np.testing.assert_array_equal(dm.observed, expected > 0)
    assert dm.n_outside == 0


@settings(max_examples=60, deadline=None)
@given(a=cloud, b=cloud)
def test_counts_sum_to_the_input_on_a_shared_grid(a: np.ndarray, b: np.ndarray) -> None:
    grid = shared_grid(a, b)
    for pts in (a, b):
        dm = density_map(pts, grid)
        assert dm.n_outside == 0
        assert dm.counts.sum() == pts.shape[0]
        assert dm.counts.dtype == np.int64
        assert dm.counts.shape == grid.shape


@settings(max_examples=60, deadline=None)
@given(a=cloud, shift=st.tuples(st.floats(-3, 3), st.floats(-3, 3)))
def test_grid_origin_is_snapped_and_matches_histogram2d(a: np.ndarray, shift: tuple[float, float]) -> None:
    b = a + np.array([shift[0], 0.0, shift[1]])
    g_a, g_ab = shared_grid(a), shared_grid(a, b)
    dx, dz = CELL_SIZE_M
    # Both grids' edges lie on the one lattice k * cell size, so their cells coincide where they overlap.
    for g in (g_a, g_ab):
        np.testing.assert_allclose(g.x_edges / dx, np.round(g.x_edges / dx), atol=1e-9)
        np.testing.assert_allclose(g.z_edges / dz, np.round(g.z_edges / dz), atol=1e-9)
    i0 = g_a.index_origin[0] - g_ab.index_origin[0]
    k0 = g_a.index_origin[1] - g_ab.index_origin[1]
    small, big = density_map(a, g_a).counts, density_map(a, g_ab).counts
    nz, nx = small.shape
    np.testing.assert_array_equal(big[k0 : k0 + nz, i0 : i0 + nx], small)
    assert big.sum() == small.sum()
    # Same counts as a histogram on those edges, for the points not within rounding of an edge
    # (left out rather than assumed away: hypothesis favours round values such as 0.0 or 1.5,
    # which lie on edges, and filtering those examples out failed its health check at times).
    on_edge = [np.abs(v / d - np.round(v / d)) < 1e-9 for v, d in ((a[:, 0], dx), (a[:, 2], dz))]
    off = a[~(on_edge[0] | on_edge[1])]
    if off.shape[0]:
        hist, _, _ = np.histogram2d(off[:, 2], off[:, 0], bins=[g_a.z_edges, g_a.x_edges])
        np.testing.assert_array_equal(density_map(off, g_a).counts, hist.astype(np.int64))


def test_observed_region_separates_gaps_from_unobserved_cells() -> None:
    # A ring of points around an empty middle; the region is the square they span.
    grid = DensityGrid((0, 0), (5, 5))
    xc, zc = grid.cell_centers()
    ring = (np.arange(5)[:, None] % 4 == 0) | (np.arange(5)[None, :] % 4 == 0)
    pts = np.c_[xc[ring], np.zeros(ring.sum()), zc[ring]]
    square = np.array([[0.0, 0.0], [0.75, 0.0], [0.75, 0.95], [0.0, 0.95]])
    dm = density_map(pts, grid, observed_region=square)
    assert dm.observed.all()
    np.testing.assert_array_equal(dm.empty_observed, ~ring)
    # A smaller region: cells outside it and without points stay unobserved.
    lower_left = np.array([[0.0, 0.0], [0.4, 0.0], [0.4, 0.5], [0.0, 0.5]])
    dm2 = density_map(pts, grid, observed_region=lower_left)
    inside = (xc < 0.4) & (zc < 0.5)
    np.testing.assert_array_equal(dm2.observed, inside | ring)
    np.testing.assert_array_equal(observed_cells(grid, shapely.Polygon(lower_left)), inside)
    assert (dm2.counts[~dm2.observed] == 0).all()


def test_points_off_the_grid_are_counted_not_lost() -> None:
    grid = DensityGrid((0, 0), (2, 2))
    pts = np.array([[0.1, 0.0, 0.1], [5.0, 0.0, 0.1], [0.1, 0.0, -1.0]])
    dm = density_map(pts, grid)
    assert dm.n_points == 1
    assert dm.n_outside == 2


def test_difference_needs_one_grid() -> None:
    pts = np.array([[0.1, 0.0, 0.1], [0.2, 0.0, 0.3]])
    moved = pts + np.array([0.15, 0.0, 0.0])
    grid = shared_grid(pts, moved)
    diff = count_difference(density_map(pts, grid), density_map(moved, grid))
    assert diff.sum() == 0
    assert np.abs(diff).sum() == 4
    with pytest.raises(ConfigError, match="different grids"):
        count_difference(density_map(pts, shared_grid(pts)), density_map(moved, shared_grid(moved)))


def test_bad_input_names_the_problem() -> None:
    with pytest.raises(InvalidPointsError, match=r"clouds\[1\].*row 0"):
        shared_grid(np.zeros((2, 3)), np.array([[np.nan, 0.0, 0.0]]))
    with pytest.raises(EmptyCloudError, match="at least one point"):
        shared_grid(np.zeros((0, 3)))
    with pytest.raises(InvalidPointsError, match=r"\(N, 3\)"):
        density_map(np.zeros((3, 2)), DensityGrid((0, 0), (1, 1)))
    with pytest.raises(ConfigError, match="cell_size"):
        shared_grid(np.zeros((1, 3)), cell_size=(0.0, 0.19))
    with pytest.raises(ConfigError, match="shape"):
        DensityGrid((0, 0), (0, 3))
    far = np.array([[0.0, 0.0, 0.0], [1e6, 0.0, 1e6]])  # a stray point a thousand km away
    with pytest.raises(ConfigError, match=r"span 1e\+06 m in x .* crop them first"):
        shared_grid(far)


@pytest.mark.realdata
def test_real_vlp16_scan_counts_every_point(real_scan: np.ndarray) -> None:
    pts = real_scan
    assert pts.shape == (14_831, 3)
    grid = shared_grid(pts)
    dm = density_map(pts, grid)
    assert dm.counts.sum() == 14_831 and dm.n_outside == 0
    # Same counts as a brute-force per-point tally of the cells.
    iz = np.floor(pts[:, 2] / 0.19).astype(int) - grid.index_origin[1]
    ix = np.floor(pts[:, 0] / 0.15).astype(int) - grid.index_origin[0]
    tally = np.zeros(grid.shape, dtype=np.int64)
    np.add.at(tally, (iz, ix), 1)
    np.testing.assert_array_equal(dm.counts, tally)
    assert grid.x_edges[0] <= pts[:, 0].min() and pts[:, 0].max() < grid.x_edges[-1]
    assert grid.z_edges[0] <= pts[:, 2].min() and pts[:, 2].max() < grid.z_edges[-1]
