"""GPS time <-> UTC nanoseconds for the protocol parsers: the INS reports milliseconds of the GPS
week, the log keeps UTC. The conversions live in :mod:`recorder.clock` (the recorder's one home for
device clocks); these are the names the parsers and the simulator use.
"""

from __future__ import annotations

from recorder.clock import GPS_EPOCH_UTC_NS, LEAP_SECONDS, WEEK_MS, resolve_ms_of_week
from recorder.clock import gps_time_to_utc_ns as gps_to_utc_ns
from recorder.clock import utc_ns_to_gps_time as utc_ns_to_gps

__all__ = [
    "GPS_EPOCH_UTC_NS",
    "LEAP_SECONDS",
    "WEEK_MS",
    "gps_to_utc_ns",
    "resolve_ms_of_week",
    "utc_ns_to_gps",
]
