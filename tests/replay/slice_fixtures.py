"""Synthetic drives for the slice and prescription tests: a level straight track, band scans."""

from __future__ import annotations

import numpy as np

from canopycorr.timeline import InsTimeline
from replay.band import BandScan

SPEED = 1.25
SCAN_S = 0.2


def level_timeline(seconds: float = 30.0, speed: float = SPEED) -> InsTimeline:
    """A straight, level drive heading east at constant speed, 50 Hz."""
    t = np.arange(0.0, seconds, 0.02)
    pos = np.stack([speed * t, np.zeros_like(t), np.zeros_like(t)], -1)
    zeros = np.zeros_like(t)
    return InsTimeline(t, zeros, zeros, np.full_like(t, 90.0), pos)


def band_at(index: int, timeline: InsTimeline, rng: np.random.Generator, n: int = 400) -> BandScan:
    """A band scan of random points across the row, x within +-1.2 m of the scan plane."""
    t0 = 1.0 + index * SCAN_S
    times = np.sort(t0 + rng.uniform(0.0, SCAN_S, n))
    body = np.stack([rng.uniform(-1.2, 1.2, n), rng.uniform(-3.75, -1.75, n), rng.uniform(-2.0, 2.0, n)], -1)
    along = timeline.distance_at(times) + body[:, 0]
    t_ref = float(np.median(times))
    return BandScan(index, t_ref, float(np.median(along)), body, body, times, along)
