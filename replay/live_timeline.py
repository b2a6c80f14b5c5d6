"""The INS timeline of a live stream: a rolling window of samples as an :class:`InsTimeline`.

A recorded drive builds one timeline from all its samples (:func:`replay.ins.build_timeline`);
a live one grows. :class:`LiveTimeline` takes the samples as they come and rebuilds an
:class:`~canopycorr.timeline.InsTimeline` of the last ``window_s`` seconds when asked (at most
once per new batch of samples), equal to the one a file replay would build from all samples:

- the ENU origin is the first sample's fix (as :func:`~replay.ins.build_timeline` does);
- the along-track distance is one odometer running over the whole stream (the same
  :data:`~replay.ins.ODOMETER_STEP_M` deadband), handed to the timeline with ``distance_m=``, so
  it stays continuous when old samples leave the window;
- repeated or backward device times are dropped, as the file replay drops repeats.

The odometer counts a sample once the vehicle is ``min_step_m`` past the last counted one, and
the distance between counted samples is linear in time; samples after the last counted one hold
its distance until the next is counted. Up to :attr:`LiveTimeline.settled_s` the distances are
final (those of the file replay); a scan is used only once it is settled (:mod:`replay.live_source`).
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np
from numpy.typing import NDArray

from canopycorr.geodesy import LocalTangentPlane
from canopycorr.timeline import DEFAULT_MAX_GAP_S, InsTimeline
from replay.ins import ODOMETER_STEP_M

FloatArray = NDArray[np.float64]

DEFAULT_WINDOW_S = 30.0
"""Seconds of INS samples the live timeline holds (the slices need a few seconds)."""


class LiveTimeline:
    """INS samples of a live stream (device time, s) as a rolling :class:`InsTimeline`."""

    def __init__(
        self,
        *,
        window_s: float = DEFAULT_WINDOW_S,
        max_gap_s: float = DEFAULT_MAX_GAP_S,
        min_step_m: float = ODOMETER_STEP_M,
    ) -> None:
        if not window_s > 0:
            raise ValueError(f"live timeline window {window_s} s: give a positive number of seconds")
        self.window_s = float(window_s)
        self.max_gap_s = float(max_gap_s)
        self.min_step_m = float(min_step_m)
        self.origin: LocalTangentPlane | None = None
        self._t: list[float] = []
        self._att: list[tuple[float, float, float]] = []
        self._geo: list[tuple[float, float, float]] = []
        self._enu: list[FloatArray] = []  # ENU blocks of the samples already placed
        self._placed = 0  # samples whose ENU position and odometer step are done
        self._counted_t: list[float] = []
        self._counted_d: list[float] = []
        self._last_counted: FloatArray | None = None
        self._last_pos: FloatArray | None = None
        self._cached: InsTimeline | None = None
        self.dropped = 0  # samples with a time not after the last one

    def __len__(self) -> int:
        return len(self._t)

    def add(
        self,
        t_s: float,
        roll_deg: float,
        pitch_deg: float,
        yaw_deg: float,
        lat: float,
        lon: float,
        alt: float,
    ) -> bool:
        """One sample; False (counted in :attr:`dropped`) when its time is not after the last one
        or a value is not finite."""
        values = (t_s, roll_deg, pitch_deg, yaw_deg, lat, lon, alt)
        if (self._t and t_s <= self._t[-1]) or not all(math.isfinite(v) for v in values):
            self.dropped += 1
            return False
        if self.origin is None:
            self.origin = LocalTangentPlane(lat, lon, alt)
        self._t.append(float(t_s))
        self._att.append((float(roll_deg), float(pitch_deg), float(yaw_deg)))
        self._geo.append((float(lat), float(lon), float(alt)))
        self._cached = None
        return True

    def _place(self) -> None:
        """ENU positions of the new samples (vectorised, as the file replay) and the odometer."""
        new = len(self._t) - self._placed
        if new <= 0:
            return
        assert self.origin is not None
        geo = np.asarray(self._geo[self._placed :], dtype=np.float64)
        enu = self.origin.to_enu(geo[:, 0], geo[:, 1], geo[:, 2])
        for i in range(new):
            t = self._t[self._placed + i]
            pos = enu[i]
            if self._last_counted is None:
                self._counted_t.append(t)
                self._counted_d.append(0.0)
                self._last_counted = pos
            elif self.min_step_m <= 0.0:
                assert self._last_pos is not None
                self._counted_t.append(t)
                self._counted_d.append(self._counted_d[-1] + float(np.linalg.norm(pos - self._last_pos)))
            else:
                step = float(np.linalg.norm(pos - self._last_counted))
                if step >= self.min_step_m:
                    self._counted_t.append(t)
                    self._counted_d.append(self._counted_d[-1] + step)
                    self._last_counted = pos
            self._last_pos = pos
        self._enu.append(enu)
        self._placed = len(self._t)

    def _prune(self) -> None:
        """Forget samples older than the window (and the odometer's counts before them)."""
        cut = bisect_right(self._t, self._t[-1] - self.window_s) - 1
        if cut <= 0:
            return
        positions = np.concatenate(self._enu) if len(self._enu) > 1 else self._enu[0]
        self._enu = [positions[cut:]]
        del self._t[:cut], self._att[:cut], self._geo[:cut]
        self._placed -= cut
        k = bisect_right(self._counted_t, self._t[0]) - 1  # the last count at or before the window
        if k > 0:
            del self._counted_t[:k], self._counted_d[:k]

    @property
    def settled_s(self) -> float:
        """Device time up to which the distances are final (the last counted sample); -inf before."""
        self._place()
        return self._counted_t[-1] if self._counted_t else -math.inf

    @property
    def t_end(self) -> float:
        """Time of the newest sample (-inf before the first)."""
        return self._t[-1] if self._t else -math.inf

    def speed_mps(self, span_s: float = 0.5) -> float:
        """Along-track speed over the last ``span_s`` of counted samples (0 with fewer than two)."""
        self._place()
        if len(self._counted_t) < 2:
            return 0.0
        t1, d1 = self._counted_t[-1], self._counted_d[-1]
        k = max(0, bisect_right(self._counted_t, t1 - span_s) - 1)
        t0, d0 = self._counted_t[k], self._counted_d[k]
        if k == len(self._counted_t) - 1 or t1 <= t0:
            t0, d0 = self._counted_t[-2], self._counted_d[-2]
        return (d1 - d0) / (t1 - t0) if t1 > t0 else 0.0

    def odometer(self) -> tuple[float, float, FloatArray]:
        """(time, distance, ENU position) of the last counted sample: the newest final reading."""
        self._place()
        assert self._last_counted is not None, "no INS sample yet"
        position = self._last_pos if self.min_step_m <= 0.0 else self._last_counted
        assert position is not None
        return self._counted_t[-1], self._counted_d[-1], position.copy()

    def newest(self, k: int = 2) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The newest ``k`` samples: times (s), attitudes (k, 3) deg, ENU positions (k, 3)."""
        self._place()
        positions = self._enu[-1] if len(self._enu[-1]) >= k else np.concatenate(self._enu)
        n = min(k, len(self._t))
        return (
            np.asarray(self._t[-n:], dtype=np.float64),
            np.asarray(self._att[-n:], dtype=np.float64),
            positions[-n:],
        )

    def timeline(self) -> InsTimeline | None:
        """The window as an :class:`InsTimeline` (None before two samples); rebuilt only when
        samples came since the last call."""
        if self._cached is not None:
            return self._cached
        if len(self._t) < 2:
            return None
        self._place()
        self._prune()
        t = np.asarray(self._t, dtype=np.float64)
        att = np.asarray(self._att, dtype=np.float64)
        positions = np.concatenate(self._enu) if len(self._enu) > 1 else self._enu[0]
        self._enu = [positions]
        distance = np.interp(t, np.asarray(self._counted_t), np.asarray(self._counted_d))
        self._cached = InsTimeline(
            t,
            att[:, 0],
            att[:, 1],
            att[:, 2],
            positions,
            max_gap_s=self.max_gap_s,
            origin=self.origin,
            min_step_m=self.min_step_m,
            distance_m=distance,
        )
        return self._cached
