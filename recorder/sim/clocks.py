"""The drive's clocks: true UTC, the VLP-16 top-of-hour counter, GPS time, the host receive clock."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from recorder.sim.config import SimConfig

IntArray = NDArray[np.int64]
HOUR_US = 3_600_000_000


class Clocks:
    """Maps simulation time (seconds after the drive's start) to each clock's integer nanoseconds."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.start_ns = int(config.start_utc_ns)

    def utc_ns(self, t_rel: NDArray[np.float64]) -> IntArray:
        """True UTC of simulation times."""
        return self.start_ns + np.round(np.asarray(t_rel) * 1e9).astype(np.int64)

    def t_rel(self, utc_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Simulation time of UTC epoch seconds."""
        return np.asarray(utc_s, dtype=np.float64) - self.start_ns * 1e-9

    def lidar_device_ns(self, t_rel: NDArray[np.float64]) -> IntArray:
        """The VLP-16's own notion of UTC (PPS-locked: exact; free-running: offset and drift)."""
        c = self.config.clock
        t = np.asarray(t_rel, dtype=np.float64)
        if c.lidar_pps_locked:
            return self.utc_ns(t)
        return self.start_ns + np.round(
            (t * (1.0 + c.lidar_drift_ppm * 1e-6) + c.lidar_offset_s) * 1e9
        ).astype(np.int64)

    def toh_us(self, t_rel: NDArray[np.float64]) -> IntArray:
        """Microseconds since the top of the hour, as the VLP-16 stamps them (truncated)."""
        return (self.lidar_device_ns(t_rel) // 1000) % HOUR_US

    def host_ns(
        self, t_rel: NDArray[np.float64], latency_s: float, jitter_s: float, rng: np.random.Generator
    ) -> IntArray:
        """Receive times on the host clock, non-decreasing (a socket delivers in order)."""
        t = np.asarray(t_rel, dtype=np.float64)
        extra = latency_s + np.abs(rng.normal(0.0, jitter_s, t.shape)) if jitter_s > 0 else latency_s
        ns = self.start_ns + np.round((t + self.config.clock.host_offset_s + extra) * 1e9).astype(np.int64)
        return np.maximum.accumulate(ns) if ns.ndim else ns
