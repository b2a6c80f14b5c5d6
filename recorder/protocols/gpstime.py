"""GPS time <-> UTC nanoseconds: the INS reports milliseconds of the GPS week, the log keeps UTC."""

from __future__ import annotations

import calendar

LEAP_SECONDS = 18
"""GPS - UTC in seconds, valid since 2017-01-01."""

GPS_EPOCH_UTC_NS = calendar.timegm((1980, 1, 6, 0, 0, 0)) * 1_000_000_000
WEEK_MS = 7 * 24 * 3600 * 1000
_MS = 1_000_000


def utc_ns_to_gps(utc_ns: int, leap_seconds: int = LEAP_SECONDS) -> tuple[int, int]:
    """UTC nanoseconds -> (GPS week, milliseconds of week), the ms floored."""
    gps_ms = (utc_ns - GPS_EPOCH_UTC_NS) // _MS + leap_seconds * 1000
    return gps_ms // WEEK_MS, gps_ms % WEEK_MS


def gps_to_utc_ns(week: int, ms_of_week: int, leap_seconds: int = LEAP_SECONDS) -> int:
    """(GPS week, ms of week) -> UTC nanoseconds."""
    return GPS_EPOCH_UTC_NS + (week * WEEK_MS + ms_of_week - leap_seconds * 1000) * _MS


def resolve_ms_of_week(ms_of_week: int, reference_utc_ns: int, leap_seconds: int = LEAP_SECONDS) -> int:
    """UTC nanoseconds of a ms-of-week stamp: the week is the one that puts it nearest the reference."""
    if not 0 <= ms_of_week < WEEK_MS:
        raise ValueError(f"GPS ms of week {ms_of_week} outside [0, {WEEK_MS})")
    week, _ = utc_ns_to_gps(reference_utc_ns, leap_seconds)
    best = gps_to_utc_ns(week, ms_of_week, leap_seconds)
    for w in (week - 1, week + 1):
        cand = gps_to_utc_ns(w, ms_of_week, leap_seconds)
        if abs(cand - reference_utc_ns) < abs(best - reference_utc_ns):
            best = cand
    return best
