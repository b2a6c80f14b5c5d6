"""Density maps as the viewer draws them: occupied cells as 2D points, coloured on a fixed scale."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from canopycorr.density import DensityGrid, DensityMap
from replay.rerun_style import _VIRIDIS, DENSITY_MAX, density_colors, density_points, ramp


def test_whole_counts_take_the_ramps_colours_to_the_bit() -> None:
    counts = np.arange(-5, 3 * DENSITY_MAX)
    expected = ramp(_VIRIDIS, counts.astype(np.float64) / DENSITY_MAX)
    for dtype in (np.int64, np.int32, np.uint16):
        c = counts[counts >= 0] if np.dtype(dtype).kind == "u" else counts
        want = expected[counts >= 0] if np.dtype(dtype).kind == "u" else expected
        got = density_colors(c.astype(dtype))
        assert got.dtype == np.uint8 and got.shape == (c.size, 3)
        np.testing.assert_array_equal(got, want)


def test_fractional_counts_still_take_the_ramp() -> None:
    counts = np.array([0.0, 12.5, 50.0, 99.9, 250.0])
    np.testing.assert_array_equal(density_colors(counts), ramp(_VIRIDIS, counts / DENSITY_MAX))
    np.testing.assert_array_equal(
        density_colors([1, 25, 50, 75, 100]), ramp(_VIRIDIS, np.array([1, 25, 50, 75, 100]) / 100)
    )


@settings(max_examples=60, deadline=None)
@given(
    nz=st.integers(1, 12),
    nx=st.integers(1, 12),
    origin=st.tuples(st.integers(-50, 50), st.integers(-50, 50)),
    cell=st.sampled_from([(0.1, 0.1), (0.05, 0.2), (0.3, 0.07)]),
    seed=st.integers(0, 2**32 - 1),
)
def test_points_are_the_occupied_cell_centres_in_row_order(
    nz: int, nx: int, origin: tuple[int, int], cell: tuple[float, float], seed: int
) -> None:
    rng = np.random.default_rng(seed)
    counts = rng.integers(0, 4, size=(nz, nx)) * rng.integers(0, 80, size=(nz, nx))
    grid = DensityGrid(origin, (nz, nx), cell)
    m = DensityMap(grid, counts, counts > 0)
    xy, colors = density_points(m)
    # What the whole grid of centres, masked, gives (the cells' centres by definition).
    xc, zc = grid.cell_centers()
    occupied = counts > 0
    np.testing.assert_array_equal(xy, np.column_stack([xc[occupied], -zc[occupied]]).astype(np.float32))
    np.testing.assert_array_equal(colors, ramp(_VIRIDIS, counts[occupied] / DENSITY_MAX))
    assert xy.dtype == np.float32 and xy.shape == (int(occupied.sum()), 2)
