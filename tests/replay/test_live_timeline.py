"""The live INS timeline equals the one a file replay builds from all samples, window after window."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from canopycorr.errors import InsTimelineError
from canopycorr.geodesy import LocalTangentPlane
from canopycorr.timeline import InsTimeline
from replay.ins import InsSamples, build_timeline
from replay.live_timeline import LiveTimeline

ORIGIN = LocalTangentPlane(39.9390, -77.2568, 180.0)
T0_NS = 1_621_521_000_000_000_000


def drive(n: int, seed: int, speed: float = 1.25, rate_hz: float = 50.0) -> InsSamples:
    """A wavy drive: speed changes, a stop, roll/pitch motion, 1 cm position noise."""
    rng = np.random.default_rng(seed)
    t_ns = T0_NS + np.arange(n, dtype=np.int64) * round(1e9 / rate_hz)
    t = (t_ns - T0_NS) / 1e9
    v = speed * (1.0 + 0.3 * np.sin(0.7 * t)) * (np.abs(t - 3.0) > 0.5)  # stands still around 3 s
    s = np.concatenate([[0.0], np.cumsum(v[1:] * np.diff(t))])
    h = math.radians(136.0) + 0.05 * np.sin(0.2 * t)
    enu = np.column_stack([s * np.sin(h), s * np.cos(h), 0.3 * np.sin(0.5 * s)])
    enu += rng.normal(0.0, 0.01, enu.shape)
    lat, lon, alt = ORIGIN.to_lla(enu)
    values = np.column_stack([2 * np.sin(t), 3 * np.sin(0.3 * t), np.degrees(h) % 360.0, lat, lon, alt])
    return InsSamples(t_ns, values, "/ins/solution", t_ns)


def live(samples: InsSamples, **kw: float) -> LiveTimeline:
    tl = LiveTimeline(**kw)
    for t, row in zip(samples.t_ns, samples.values, strict=True):
        tl.add(t / 1e9, *row)
    return tl


def assert_same(got: InsTimeline, want: InsTimeline, times: np.ndarray) -> None:
    np.testing.assert_allclose(got.distance_at(times), want.distance_at(times), atol=1e-9, rtol=0)
    np.testing.assert_allclose(got.position_at(times), want.position_at(times), atol=1e-9, rtol=0)
    np.testing.assert_allclose(got.rotation_at(times), want.rotation_at(times), atol=1e-12, rtol=0)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(min_value=3, max_value=600), seed=st.integers(0, 10_000), cut=st.floats(0.1, 1.0))
def test_the_live_timeline_is_the_file_replays_up_to_its_settled_time(n, seed, cut):
    samples = drive(n, seed)
    want = build_timeline(samples)
    k = max(2, int(cut * n))  # the stream so far
    tl = live(InsSamples(samples.t_ns[:k], samples.values[:k], samples.source, samples.receive_ns[:k]))
    got = tl.timeline()
    assert got is not None and got.origin == want.origin
    settled = tl.settled_s
    assert got.t_start <= settled <= got.t_end
    times = got.t_s[got.t_s <= settled]
    assert_same(got, want, times)
    t, d, p = tl.odometer()
    assert t == settled and d == pytest.approx(float(want.distance_at(t)), abs=1e-9)
    np.testing.assert_allclose(p, want.position_at(t), atol=1e-9)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), window=st.floats(0.5, 4.0))
def test_a_rolling_window_keeps_the_distance_continuous(seed, window):
    samples = drive(500, seed)  # 10 s
    want = build_timeline(samples)
    tl = LiveTimeline(window_s=window)
    rebuilt = 0
    for i, (t, row) in enumerate(zip(samples.t_ns, samples.values, strict=True)):
        tl.add(t / 1e9, *row)
        if i % 25 == 24:  # rebuilt now and then, as once per scan
            got = tl.timeline()
            assert got is not None and got.t_end - got.t_start <= window + 0.02 + 1e-6  # one sample before
            times = got.t_s[got.t_s <= tl.settled_s]
            assert_same(got, want, times)
            rebuilt += 1
    assert rebuilt == 20


def test_backward_repeated_and_non_finite_samples_are_dropped_and_counted():
    samples = drive(10, 1)
    tl = live(samples)
    row = samples.values[3]
    assert not tl.add(samples.t_ns[3] / 1e9, *row)  # backward
    assert not tl.add(samples.t_ns[-1] / 1e9, *row)  # repeated
    assert not tl.add(samples.t_ns[-1] / 1e9 + 0.02, math.nan, *row[1:])
    assert tl.dropped == 3 and len(tl) == 10


def test_before_two_samples_there_is_no_timeline_and_the_window_must_be_positive():
    tl = LiveTimeline()
    assert tl.timeline() is None and tl.settled_s == -math.inf
    with pytest.raises(ValueError, match="window"):
        LiveTimeline(window_s=0.0)


def test_a_given_distance_must_match_the_samples_and_never_decrease():
    t = np.array([0.0, 1.0, 2.0])
    z = np.zeros(3)
    pos = np.column_stack([t, z, z])
    tl = InsTimeline(t, z, z, z, pos, distance_m=[5.0, 6.0, 7.5], max_gap_s=2.0)
    assert float(tl.distance_at(1.5)) == pytest.approx(6.75)
    with pytest.raises(InsTimelineError, match="decreases at sample 2"):
        InsTimeline(t, z, z, z, pos, distance_m=[5.0, 6.0, 5.5])
    with pytest.raises(InsTimelineError, match="distance_m has 2"):
        InsTimeline(t, z, z, z, pos, distance_m=[5.0, 6.0])
