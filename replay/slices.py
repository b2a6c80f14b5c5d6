"""The row cut into slices along the track: every band scan's points into the slices they fall in.

A band point's along-row coordinate is the track distance at its time plus its base_link x
(:attr:`replay.band.BandScan.along_m`); the slice of a point is ``floor(along / slice_m)``. Each
scan's points in a slice become one :class:`SlicePart` (the points in base_link with the scan's
sensing pose), so a correction can carry them to the nozzle later. A slice is complete once the
sensor is :data:`REACH_M` past its end: no later scan reaches that far back (a VLP-16 on its side
sees at most about 1.2 m along the row either side of its scan plane within the band; on the
simulated drives the farthest back was 1.10 m). Only the
slices not yet complete are buffered: a few metres of points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from canopycorr.correction import Pose
from canopycorr.errors import CanopycorrError, ConfigError
from canopycorr.timeline import InsTimeline
from replay.band import BandScan

FloatArray = NDArray[np.float64]

#: How far (m) behind the sensor a later scan may still add points to a slice: the band's
#: farthest point at the VLP-16's 15 deg elevation, tan(15 deg) x 4.5 m = 1.21 m, with a margin.
REACH_M = 1.5


@dataclass(frozen=True, eq=False)
class SlicePart:
    """The points of one band scan that fall in a slice, in base_link at that scan's reference
    time, their firing times, and the sensing pose (the INS pose at the reference time).

    ``raw_body`` are the same points as measured (not deskewed), for scoring against the truth;
    None when ``points_body`` are the measured ones.
    """

    pose_sense: Pose
    points_body: FloatArray
    times_s: FloatArray
    raw_body: FloatArray | None = None

    @property
    def measured(self) -> FloatArray:
        """The points as measured (each at its own firing time)."""
        return self.points_body if self.raw_body is None else self.raw_body


@dataclass(frozen=True, eq=False)
class SliceCloud:
    """A complete slice: its index along the row, its along-row span (m) and its points."""

    index: int
    row_start_m: float
    row_end_m: float
    parts: tuple[SlicePart, ...]

    @property
    def n_points(self) -> int:
        return sum(p.points_body.shape[0] for p in self.parts)

    @cached_property
    def sense_poses(self) -> tuple[FloatArray, FloatArray]:
        """The parts' sensing poses stacked: rotations (m, 3, 3) and positions (m, 3)."""
        if not self.parts:
            return np.zeros((0, 3, 3)), np.zeros((0, 3))
        rotations = np.stack([p.pose_sense.rotation for p in self.parts])
        return rotations, np.stack([p.pose_sense.translation for p in self.parts])


class SliceAccumulator:
    """Band scans in, complete slices out (in along-row order), with a bounded buffer."""

    def __init__(self, slice_m: float, *, reach_m: float = REACH_M, min_z_m: float = -math.inf) -> None:
        """``min_z_m``: band points below this base_link z are no canopy and are not kept."""
        if not (math.isfinite(slice_m) and slice_m > 0):
            raise ConfigError(f"slice length must be > 0 m, got {slice_m!r}")
        if not (math.isfinite(reach_m) and reach_m >= 0):
            raise ConfigError(f"slice reach must be >= 0 m, got {reach_m!r}")
        self.slice_m = float(slice_m)
        self.reach_m = float(reach_m)
        self.min_z_m = float(min_z_m)
        self._open: dict[int, list[SlicePart]] = {}
        self._done_below = -(2**62)  # slices with a smaller index were handed out
        self.points_in = 0
        self.points_late = 0  # points that fell in a slice already handed out (counted, dropped)
        self.notes: list[str] = []

    def _index(self, along_m: FloatArray) -> NDArray[np.int64]:
        return np.floor(along_m / self.slice_m).astype(np.int64)

    def add(self, band: BandScan, timeline: InsTimeline) -> list[SliceCloud]:
        """Sort the band's canopy points into slices; return the slices now complete."""
        keep = band.points[:, 2] >= self.min_z_m if math.isfinite(self.min_z_m) else None
        points, along, times = band.points, band.along_m, band.times_s
        raw = None if band.raw is band.points else band.raw
        if keep is not None and not keep.all():
            points, along, times = points[keep], along[keep], times[keep]
            raw = None if raw is None else raw[keep]
        if points.shape[0]:
            try:
                pose = timeline.pose_at(band.t_ref_s)
            except CanopycorrError as exc:
                self.notes.append(f"scan {band.index}: no sensing pose ({exc})")
                return []
            self._sort_in(pose, points, along, times, raw)
        try:
            head = float(timeline.distance_at(float(band.times_s.min())))
        except CanopycorrError:
            return []
        return self._complete_below(self._index(np.array([head - self.reach_m]))[0])

    def _sort_in(
        self,
        pose: Pose,
        points: FloatArray,
        along: FloatArray,
        times: FloatArray,
        raw: FloatArray | None,
    ) -> None:
        idx = self._index(along)
        self.points_in += idx.size
        order = np.argsort(idx, kind="stable")
        keys, starts = np.unique(idx[order], return_index=True)
        ends = np.append(starts[1:], idx.size)
        for key, a, b in zip(keys.tolist(), starts.tolist(), ends.tolist(), strict=True):
            rows = order[a:b]
            if key < self._done_below:
                self.points_late += rows.size
                continue
            part = SlicePart(pose, points[rows], times[rows], None if raw is None else raw[rows])
            self._open.setdefault(key, []).append(part)

    def _complete_below(self, index: int) -> list[SliceCloud]:
        if index <= self._done_below:
            return []
        ready = sorted(k for k in self._open if k < index)
        self._done_below = index
        return [self._cloud(k) for k in ready]

    def _cloud(self, key: int) -> SliceCloud:
        parts = tuple(self._open.pop(key))
        return SliceCloud(key, key * self.slice_m, (key + 1) * self.slice_m, parts)

    def finish(self) -> list[SliceCloud]:
        """Every slice still open (the drive ended)."""
        out = [self._cloud(k) for k in sorted(self._open)]
        self._done_below = 2**62
        return out

    @property
    def buffered(self) -> int:
        """Slices held open now."""
        return len(self._open)


__all__ = ["REACH_M", "SliceAccumulator", "SliceCloud", "SlicePart"]
