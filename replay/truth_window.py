"""The truth poses around the trees being scored, read from the drive in one lazy pass.

Scoring a tree against the truth needs the true track from the tree's scan to the moment the
farthest nozzle passes it: a few seconds. Holding the whole ``/truth/pose`` track (200 Hz, about
1.8 MB a minute) would make a replay's memory grow with the drive's length, so the window reads
the track in time order as the trees advance, only as far as the current tree needs, and lets go
of what lies behind it. Trees come in time order; one that lies before the window starts the
pass again from the beginning of the file. :meth:`TruthWindow.span` cuts out one tree's stretch as
a record of its own, which the tree's job carries to whichever process scores it.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from recorder import logformat as lf
from replay.indexed import iter_indexed_rows
from replay.reader import ReplayInputError, TruthTrack, iter_messages
from replay.truth import TruthPoses

FloatArray = NDArray[np.float64]
_NS = 1_000_000_000

#: Poses decoded at a time when the file has no message indexes (5 s at 200 Hz).
BATCH = 1000
#: Seconds kept before the earliest point of the current tree.
KEEP_BEFORE_S = 1.0
#: Seconds of truth a tree's span starts before its earliest point.
SPAN_BEFORE_S = 0.05
#: Metres of true track needed beyond the farthest nozzle pass.
AHEAD_MARGIN_M = 0.5
#: Metres read ahead once more is needed, so the interpolator is rebuilt every few trees, not for each.
READ_AHEAD_M = 10.0


def iter_truth(path: str | Path, *, recover: bool = False) -> Iterator[lf.PoseArrays]:
    """The truth poses in file order, a batch at a time: a chunk's worth through the message
    indexes (decoded as byte rows), else ``BATCH`` messages read one by one."""
    chunks = None if recover else iter_indexed_rows(path, [lf.TOPIC_TRUTH_POSE])
    if chunks is None:
        yield from _iter_truth_messages(path, recover)
        return
    for chunk in chunks:
        parts = [(g, _decode(path, g.rows, g.log_time_ns)) for g in chunk.groups]
        if not parts:
            continue
        order = np.argsort(np.concatenate([g.order for g, _ in parts]), kind="stable")
        yield lf.PoseArrays(
            np.concatenate([a.stamp_ns for _, a in parts])[order],
            np.concatenate([a.translation for _, a in parts])[order],
            np.concatenate([a.quaternion_xyzw for _, a in parts])[order],
        )


def _iter_truth_messages(path: str | Path, recover: bool) -> Iterator[lf.PoseArrays]:
    payloads: list[bytes] = []
    times: list[int] = []
    for m in iter_messages(path, [lf.TOPIC_TRUTH_POSE], recover=recover):
        payloads.append(m.data)
        times.append(m.log_time_ns)
        if len(payloads) >= BATCH:
            yield _decode_payloads(path, payloads, times)
            payloads, times = [], []
    if payloads:
        yield _decode_payloads(path, payloads, times)


def _decode(path: str | Path, rows: NDArray[np.uint8], log_time_ns: NDArray[np.int64]) -> lf.PoseArrays:
    try:
        return lf.decode_pose_stamped_rows(rows)
    except lf.BatchDecodeError as exc:
        t = int(log_time_ns[exc.index])
        raise ReplayInputError(f"{path}: {lf.TOPIC_TRUTH_POSE} at log time {t} ns: {exc.error}") from exc


def _decode_payloads(path: str | Path, payloads: list[bytes], times: list[int]) -> lf.PoseArrays:
    try:
        return lf.decode_pose_stamped_batch(payloads)
    except lf.BatchDecodeError as exc:
        raise ReplayInputError(
            f"{path}: {lf.TOPIC_TRUTH_POSE} at log time {times[exc.index]} ns: {exc.error}"
        ) from exc


def has_truth(path: str | Path, *, recover: bool = False) -> bool:
    """Whether the drive holds truth poses (a simulated drive)."""
    return next(iter(iter_messages(path, [lf.TOPIC_TRUTH_POSE], recover=recover)), None) is not None


class TruthWindow:
    """A sliding window over the drive's truth poses; :meth:`around` gives one tree's span."""

    def __init__(self, path: str | Path, *, recover: bool = False) -> None:
        self._path = Path(path)
        self._recover = recover
        self._source: Iterator[lf.PoseArrays] | None = None
        self._at_end = False
        self._last_ns = -1
        self._t = np.zeros(0)
        self._rot = np.zeros((0, 3, 3))
        self._pos = np.zeros((0, 3))
        self._poses: TruthPoses | None = None
        self._dropped_to = -np.inf  # poses before this time have been let go of
        self.passes = 0

    @property
    def span_s(self) -> tuple[float, float] | None:
        """First and last time held, or None when empty."""
        return None if self._t.size == 0 else (float(self._t[0]), float(self._t[-1]))

    def around(self, t_first_s: float, t_ref_s: float, ahead_m: float) -> TruthPoses | None:
        """Truth from ``t_first_s`` until the track is ``ahead_m`` past its ``t_ref_s`` position.

        Covers as much of that as the file holds (the end of the drive may cut it short); None when
        the file holds fewer than two poses there.
        """
        self._advance(t_first_s, t_ref_s, ahead_m)
        if self._poses is None and self._t.size >= 2:
            self._poses = TruthPoses(self._t, self._rot, self._pos)
        return self._poses

    def _advance(self, t_first_s: float, t_ref_s: float, ahead_m: float) -> None:
        """Read on (or start again) until the window holds what a tree at ``t_ref_s`` needs."""
        if self._source is None or t_first_s < self._dropped_to:
            self._restart()
        drop_before = t_first_s - KEEP_BEFORE_S
        if not self._covers(t_ref_s, ahead_m + AHEAD_MARGIN_M):
            while not self._at_end and not self._covers(t_ref_s, ahead_m + AHEAD_MARGIN_M + READ_AHEAD_M):
                self._read_batch(drop_before)

    def span(self, t_first_s: float, t_ref_s: float, ahead_m: float) -> TruthTrack | None:
        """The poses one tree needs, as a record of its own (a copy): from just before
        ``t_first_s`` until the track is ``ahead_m`` (plus a margin) past its ``t_ref_s``
        position, or to the end of the drive; None with fewer than two poses.

        It depends only on the tree and the file, not on the window's state, so a tree scores the
        same in any process.
        """
        self._advance(t_first_s, t_ref_s, ahead_m)
        t, pos = self._t, self._pos
        lo = max(int(np.searchsorted(t, t_first_s - SPAN_BEFORE_S, side="right")) - 1, 0)
        i = max(int(np.searchsorted(t, t_ref_s)) - 1, 0)
        run = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos[i:], axis=0), axis=1))])
        past = np.flatnonzero(run > ahead_m + AHEAD_MARGIN_M)
        hi = i + int(past[0]) + 1 if past.size else t.size
        if hi - lo < 2:
            return None
        return TruthTrack(t[lo:hi].copy(), self._rot[lo:hi].copy(), pos[lo:hi].copy())

    def _covers(self, t_ref_s: float, ahead_m: float) -> bool:
        t = self._t
        if t.size < 2 or t[-1] <= t_ref_s:
            return False
        i = max(int(np.searchsorted(t, t_ref_s)) - 1, 0)
        return float(np.linalg.norm(np.diff(self._pos[i:], axis=0), axis=1).sum()) > ahead_m

    def _restart(self) -> None:
        self._source = iter_truth(self._path, recover=self._recover)
        self._at_end, self._last_ns, self._poses, self._dropped_to = False, -1, None, -np.inf
        self._t, self._rot, self._pos = np.zeros(0), np.zeros((0, 3, 3)), np.zeros((0, 3))
        self.passes += 1

    def _read_batch(self, drop_before_s: float) -> None:
        assert self._source is not None
        batch = next(self._source, None)
        keep = self._t >= drop_before_s
        if not keep.all():
            self._dropped_to = max(self._dropped_to, drop_before_s)
        if batch is None:
            self._at_end = True
            if not keep.all():
                self._t, self._rot, self._pos = self._t[keep], self._rot[keep], self._pos[keep]
                self._poses = None
            return
        # Sorted within the batch; stamps at or before the last one kept are left out (repeats, or
        # out of order across batches): the track keeps strictly increasing times.
        by_time = np.argsort(batch.stamp_ns, kind="stable")
        batch = lf.PoseArrays(
            batch.stamp_ns[by_time], batch.translation[by_time], batch.quaternion_xyzw[by_time]
        )
        stamps = batch.stamp_ns
        fresh = np.zeros(stamps.size, dtype=bool)
        if stamps.size:
            running = np.maximum.accumulate(np.concatenate([[self._last_ns], stamps]))
            fresh = stamps > running[:-1]
            self._last_ns = int(running[-1])
        t = stamps[fresh] / _NS
        rot = (
            Rotation.from_quat(batch.quaternion_xyzw[fresh]).as_matrix()
            if fresh.any()
            else np.zeros((0, 3, 3))
        )
        self._t = np.concatenate([self._t[keep], t])
        self._rot = np.concatenate([self._rot[keep], rot])
        self._pos = np.concatenate([self._pos[keep], batch.translation[fresh]])
        self._poses = None
