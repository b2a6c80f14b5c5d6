"""Host clock, VLP-16 top-of-hour resolution, GPS time and offset estimation."""

from __future__ import annotations

import datetime as dt
import itertools

import pytest
from hypothesis import given
from hypothesis import strategies as st

from recorder.clock import (
    GPS_EPOCH_UTC_NS,
    HOUR_NS,
    LEAP_SECONDS,
    HostClock,
    OffsetEstimator,
    gps_time_to_utc_ns,
    resolve_ms_of_week,
    resolve_top_of_hour,
    utc_ns_to_gps_time,
)


def utc_ns(*args: int) -> int:
    return int(dt.datetime(*args, tzinfo=dt.UTC).timestamp()) * 1_000_000_000


def test_top_of_hour_exact_values():
    ref = utc_ns(2015, 7, 23, 21, 41, 8)
    # gadomski position packet: TOH 2467.110195 s -> 21:41:07.110195
    assert resolve_top_of_hour(2_467_110_195, ref) == utc_ns(2015, 7, 23, 21, 41, 7) + 110_195_000
    # stamp near the end of the hour, reference just after the top of the next hour: previous hour
    ref2 = utc_ns(2015, 7, 23, 22, 0, 1)
    assert resolve_top_of_hour(3_599_999_000, ref2) == utc_ns(2015, 7, 23, 21, 59, 59) + 999_000_000
    # stamp just after the top of the hour, reference just before it: next hour
    ref3 = utc_ns(2015, 7, 23, 21, 59, 59)
    assert resolve_top_of_hour(500_000, ref3) == utc_ns(2015, 7, 23, 22, 0, 0) + 500_000_000


@given(st.integers(0, 3_599_999_999), st.integers(10**18, 2 * 10**18))
def test_top_of_hour_lands_within_half_an_hour_on_the_right_phase(toh, ref):
    t = resolve_top_of_hour(toh, ref)
    assert -HOUR_NS // 2 < t - ref <= HOUR_NS // 2
    assert t % HOUR_NS == toh * 1000


def test_top_of_hour_out_of_range_is_refused():
    with pytest.raises(ValueError, match="3600000000 us outside"):
        resolve_top_of_hour(3_600_000_000, 0)


def test_gps_time_known_epochs():
    # GPS week 2000 starts 2018-05-06 00:00:00 GPS = 2018-05-05 23:59:42 UTC (18 leap seconds).
    assert gps_time_to_utc_ns(2000, 0) == utc_ns(2018, 5, 5, 23, 59, 42)
    assert gps_time_to_utc_ns(0, 0, leap_seconds=0) == utc_ns(1980, 1, 6)
    assert utc_ns_to_gps_time(utc_ns(2018, 5, 5, 23, 59, 42) + 1_500_000) == (2000, 1)
    with pytest.raises(ValueError, match="ms_of_week=604800000"):
        gps_time_to_utc_ns(2000, 604_800_000)


@given(
    st.integers(1_400_000_000 * 10**9, 2_000_000_000 * 10**9),
    st.integers(-3 * 86400 * 1000, 3 * 86400 * 1000),
)
def test_ms_of_week_resolves_to_the_nearest_week(ref, delta_ms):
    true_ns = ref + delta_ms * 1_000_000
    true_ns -= true_ns % 1_000_000
    _, ms = utc_ns_to_gps_time(true_ns)
    assert resolve_ms_of_week(ms, ref) == true_ns


def test_host_clock_never_goes_back_and_tracks_wall_time():
    clock = HostClock()
    values = [clock.now_ns() for _ in range(10_000)]
    assert all(b >= a for a, b in itertools.pairwise(values))
    assert abs(clock.drift_from_wall_ns()) < 1_000_000_000


def test_offset_estimator_upper_envelope_jitter_and_minimum():
    est = OffsetEstimator("vlp16", window=5)
    assert est.estimate() is None
    for device, host in [(100, 110), (200, 205), (300, 330), (400, 401), (500, 520), (600, 612)]:
        est.update(device, host)
    e = est.estimate()
    assert e is not None
    # window holds the last five: offsets -5, -30, -1, -20, -12 -> sorted -30 -20 -12 -5 -1
    assert e.samples == 6
    assert e.offset_s == pytest.approx(-1e-9)  # the fastest delivery, not the median (-12)
    assert e.min_offset_s == pytest.approx(-30e-9)
    assert e.jitter_s == pytest.approx((-5 - -20) / 2 * 1e-9)


def test_the_protocol_parsers_use_the_clocks_gps_time():
    # one implementation: the parser and the simulator call the clock's functions, not a second copy
    from recorder.protocols import inertiallabs
    from recorder.sim import ins

    assert inertiallabs.resolve_ms_of_week is resolve_ms_of_week
    assert inertiallabs.utc_ns_to_gps_time is utc_ns_to_gps_time
    assert ins.utc_ns_to_gps_time is utc_ns_to_gps_time
    assert LEAP_SECONDS == 18 and utc_ns(1980, 1, 6) == GPS_EPOCH_UTC_NS
    assert gps_time_to_utc_ns(*utc_ns_to_gps_time(utc_ns(2021, 6, 1))) == utc_ns(2021, 6, 1)


def test_host_clock_ignores_wall_clock_steps(monkeypatch):
    clock = HostClock()
    before = clock.now_ns()
    monkeypatch.setattr("recorder.clock.time.time_ns", lambda: 0)  # the wall clock jumps to 1970
    after = clock.now_ns()
    assert after >= before
    assert clock.drift_from_wall_ns() < -1_000_000_000 * 1_000_000_000
