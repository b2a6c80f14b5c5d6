"""Tests of the slice accumulator: every band point in exactly one slice, slices out in order."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from replay.slices import REACH_M, SliceAccumulator
from tests.replay.slice_fixtures import SCAN_S, SPEED, band_at, level_timeline


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.sampled_from([0.1, 0.25, 0.5]))
def test_every_point_lands_in_exactly_one_slice(seed: int, scans: int, slice_m: float) -> None:
    rng = np.random.default_rng(seed)
    timeline = level_timeline()
    acc = SliceAccumulator(slice_m)
    bands = [band_at(i, timeline, rng) for i in range(scans)]
    clouds = [c for b in bands for c in acc.add(b, timeline)]
    clouds += acc.finish()
    assert acc.points_late == 0
    assert sum(c.n_points for c in clouds) == sum(b.points.shape[0] for b in bands) == acc.points_in
    indices = [c.index for c in clouds]
    assert indices == sorted(set(indices))  # each slice once, in order along the row
    for c in clouds:
        for part in c.parts:
            along = timeline.distance_at(part.times_s) + part.points_body[:, 0]
            assert np.all((along >= c.row_start_m - 1e-9) & (along < c.row_end_m + 1e-9))
    # every band point found again, as a set of (time, x) pairs
    got = np.sort(np.concatenate([p.times_s for c in clouds for p in c.parts]))
    np.testing.assert_array_equal(got, np.sort(np.concatenate([b.times_s for b in bands])))


def test_slices_come_out_once_the_sensor_is_reach_past_them() -> None:
    rng = np.random.default_rng(1)
    timeline = level_timeline()
    acc = SliceAccumulator(0.25)
    for i in range(60):
        band = band_at(i, timeline, rng)
        for cloud in acc.add(band, timeline):
            head = float(timeline.distance_at(band.times_s.min()))
            assert cloud.row_end_m <= head - REACH_M + 1e-9
        assert acc.buffered <= (REACH_M + 1.2 + 2 * SCAN_S * SPEED) / 0.25 + 2  # a few metres only


def test_points_below_the_canopy_floor_are_not_kept() -> None:
    rng = np.random.default_rng(2)
    timeline = level_timeline()
    acc = SliceAccumulator(0.25, min_z_m=0.0)
    band = band_at(0, timeline, rng)
    acc.add(band, timeline)
    clouds = acc.finish()
    assert sum(c.n_points for c in clouds) == int(np.count_nonzero(band.points[:, 2] >= 0.0))
    assert all(np.all(p.points_body[:, 2] >= 0.0) for c in clouds for p in c.parts)
