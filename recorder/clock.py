"""The recorder's one host clock and the mapping of device clocks to UTC.

* :class:`HostClock`: wall-clock nanoseconds anchored once to the monotonic clock, so receive
  stamps never jump backwards mid-drive (NTP steps, manual clock changes).
* VLP-16 stamps are microseconds since the top of the UTC hour; :func:`resolve_top_of_hour`
  resolves them against a reference time to a full UTC time (the nearest candidate hour).
* INS stamps are GPS time (week, ms of week); :func:`gps_time_to_utc_ns` subtracts the leap
  seconds, :func:`resolve_ms_of_week` resolves a bare ms-of-week against a reference time.
* :class:`OffsetEstimator` tracks each device's offset (device - host, fastest delivery) for stats
  and metadata.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass

NS_PER_S = 1_000_000_000
HOUR_NS = 3600 * NS_PER_S
WEEK_NS = 7 * 86400 * NS_PER_S
WEEK_MS = 7 * 86400 * 1000
TOP_OF_HOUR_US_MAX = 3600 * 1_000_000
LEAP_SECONDS = 18
"""GPS - UTC in seconds, valid since 2017-01-01 (no leap second announced since)."""
GPS_EPOCH_UTC_NS = 315_964_800 * NS_PER_S
"""1980-01-06T00:00:00Z as UTC epoch nanoseconds."""


class HostClock:
    """Wall-clock UTC nanoseconds that advance with the monotonic clock and never step backwards."""

    def __init__(self) -> None:
        self._anchor_wall_ns = time.time_ns()
        self._anchor_mono_ns = time.monotonic_ns()

    def now_ns(self) -> int:
        return self._anchor_wall_ns + (time.monotonic_ns() - self._anchor_mono_ns)

    @property
    def anchors(self) -> tuple[int, int]:
        """(wall, monotonic) ns at the anchor: the same clock rebuilt in another process
        (:meth:`from_anchors`; the monotonic clock is the system's)."""
        return self._anchor_wall_ns, self._anchor_mono_ns

    @classmethod
    def from_anchors(cls, wall_ns: int, mono_ns: int) -> HostClock:
        clock = cls()
        clock._anchor_wall_ns, clock._anchor_mono_ns = int(wall_ns), int(mono_ns)
        return clock

    def drift_from_wall_ns(self) -> int:
        """How far the wall clock has moved from this clock since the anchor (NTP slews and steps)."""
        return time.time_ns() - self.now_ns()


def resolve_top_of_hour(toh_us: int, reference_ns: int) -> int:
    """Full UTC ns of a VLP-16 top-of-hour stamp: the candidate hour nearest ``reference_ns``.

    The result lies within +/-30 min of the reference, as velodyne-decoder's time conversion does.
    Raises ValueError for a stamp outside 0..3599999999 us.
    """
    if not 0 <= toh_us < TOP_OF_HOUR_US_MAX:
        raise ValueError(f"top-of-hour stamp {toh_us} us outside 0..{TOP_OF_HOUR_US_MAX - 1}")
    hour = reference_ns - reference_ns % HOUR_NS
    t = hour + toh_us * 1000
    d = t - reference_ns
    if d > HOUR_NS // 2:
        t -= HOUR_NS
    elif d <= -HOUR_NS // 2:
        t += HOUR_NS
    return t


def vlp16_device_time_ns(toh_us: int, receive_ns: int) -> int:
    """Device time (UTC ns) of a VLP-16 top-of-hour stamp, resolved near its receive time.

    A stamp outside the hour (a corrupt field; the packet itself is kept untouched) gives the
    receive time, so every packet still has a device time.
    """
    if 0 <= toh_us < TOP_OF_HOUR_US_MAX:
        return resolve_top_of_hour(toh_us, receive_ns)
    return receive_ns


def gps_time_to_utc_ns(week: int, ms_of_week: int, leap_seconds: int = LEAP_SECONDS) -> int:
    """GPS week and milliseconds of week -> UTC epoch nanoseconds (GPS time minus leap seconds)."""
    if week < 0 or not 0 <= ms_of_week < WEEK_MS:
        raise ValueError(f"GPS time week={week} ms_of_week={ms_of_week} out of range")
    return GPS_EPOCH_UTC_NS + week * WEEK_NS + ms_of_week * 1_000_000 - leap_seconds * NS_PER_S


def utc_ns_to_gps_time(utc_ns: int, leap_seconds: int = LEAP_SECONDS) -> tuple[int, int]:
    """Inverse of :func:`gps_time_to_utc_ns` (to the millisecond, rounding down)."""
    gps_ns = utc_ns - GPS_EPOCH_UTC_NS + leap_seconds * NS_PER_S
    week, rest = divmod(gps_ns, WEEK_NS)
    return int(week), int(rest // 1_000_000)


def resolve_ms_of_week(ms_of_week: int, reference_ns: int, leap_seconds: int = LEAP_SECONDS) -> int:
    """UTC ns of a bare GPS ms-of-week: the week that puts it nearest ``reference_ns``."""
    week, _ = utc_ns_to_gps_time(reference_ns, leap_seconds)
    best: int | None = None
    for w in (week - 1, week, week + 1):
        if w < 0:
            continue
        t = gps_time_to_utc_ns(w, ms_of_week, leap_seconds)
        if best is None or abs(t - reference_ns) < abs(best - reference_ns):
            best = t
    assert best is not None
    return best


@dataclass(frozen=True)
class ClockOffset:
    """Device clock minus host clock over the recent window, in seconds.

    ``offset_s`` is the upper envelope (the fastest delivery: receive delays only ever add);
    ``jitter_s`` the inter-quartile half-range of the receive delays (host scheduling, not the
    sensor); ``min_offset_s`` the slowest delivery.
    """

    device: str
    samples: int
    offset_s: float
    jitter_s: float
    min_offset_s: float

    def as_dict(self) -> dict[str, float | int]:
        return {
            "samples": self.samples,
            "offset_s": self.offset_s,
            "jitter_s": self.jitter_s,
            "min_offset_s": self.min_offset_s,
        }


class OffsetEstimator:
    """Running estimate of ``device_ns - host_receive_ns`` for one device (thread-safe, bounded).

    ``device - host = offset - delay`` with ``delay >= 0``: the maximum over the last ``window``
    samples (the fastest delivery) estimates the offset; a median or mean would add the typical
    delay, which grows with the host's load. The jitter is the inter-quartile half-range of the
    delays. Feed one sample per device message.
    """

    def __init__(self, device: str, window: int = 512) -> None:
        self.device = device
        self._window: deque[int] = deque(maxlen=window)
        self._count = 0
        self._lock = threading.Lock()

    def update(self, device_ns: int, host_ns: int) -> None:
        with self._lock:
            self._window.append(device_ns - host_ns)
            self._count += 1

    @property
    def count(self) -> int:
        return self._count

    def estimate(self) -> ClockOffset | None:
        """The current estimate, or None before the first sample."""
        with self._lock:
            values = list(self._window)
            count = self._count
        if not values:
            return None
        values.sort()
        q1 = values[len(values) // 4]
        q3 = values[(3 * len(values)) // 4]
        return ClockOffset(
            self.device, count, values[-1] / NS_PER_S, (q3 - q1) / 2 / NS_PER_S, values[0] / NS_PER_S
        )
