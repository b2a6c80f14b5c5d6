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

from collections import deque
from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from recorder import logformat as lf
from replay.errors import ReplayError
from replay.messages import DriveLike, drive_file
from replay.truth_stream import TruthTrack, iter_truth

FloatArray = NDArray[np.float64]
_NS = 1_000_000_000

#: Seconds kept before the earliest point of the current tree.
KEEP_BEFORE_S = 1.0
#: Seconds of truth a tree's span starts before its earliest point.
SPAN_BEFORE_S = 0.05
#: Metres of true track needed beyond the farthest nozzle pass.
AHEAD_MARGIN_M = 0.5


def has_truth(drive: DriveLike, *, recover: bool = False) -> bool:
    """Whether the drive holds truth poses (a simulated drive): from the summary statistics when
    there are some, else by reading up to the first pose. ``recover`` only for a path."""
    f = drive_file(drive, recover)
    count = f.message_count(lf.TOPIC_TRUTH_POSE)
    if count is not None:
        return count > 0
    return next(iter(f.messages([lf.TOPIC_TRUTH_POSE])), None) is not None


#: Poses a feed holds before it gives up (5 minutes at 200 Hz, about 4 MB): a long stretch without
#: trees would otherwise queue the truth of all of it; the window then reads the file instead.
MAX_FED_POSES = 60_000


class TruthFeed:
    """The truth poses handed on, a chunk's batch at a time, by a reader that decompresses the
    drive anyway (the decoding process: :mod:`replay.decode_worker`), so the window need not read
    the file a second time. Batches are those :func:`replay.truth_stream.iter_truth` yields, in
    its order. The feed ends with the drive, or is abandoned (its reader stopped early, could not
    forward, or too much is queued): then the window reads the file itself, from the start.
    """

    def __init__(self) -> None:
        self._batches: deque[lf.PoseArrays] = deque()
        self._queued = 0
        self.ended = False
        self.abandoned = False

    def add(self, batch: lf.PoseArrays) -> None:
        if self.ended or self.abandoned:
            return
        self._batches.append(batch)
        self._queued += len(batch)
        if self._queued > MAX_FED_POSES:
            self.abandon()

    def end(self) -> None:
        """Every batch of the drive has been added."""
        if not self.abandoned:
            self.ended = True

    def abandon(self) -> None:
        if not self.ended:
            self.abandoned = True
            self._batches.clear()
            self._queued = 0

    def take(self) -> lf.PoseArrays | None:
        """The next batch; None when none is there now (see :attr:`ended`, :attr:`abandoned`)."""
        if not self._batches:
            return None
        batch = self._batches.popleft()
        self._queued -= len(batch)
        return batch


class _NotYet(ReplayError):
    """The feed holds too little for the tree yet (more comes as the drive is read on)."""


class TruthWindow:
    """A sliding window over the drive's truth poses; :meth:`span` cuts out one tree's stretch.

    With a ``feed`` the first pass takes the poses from it instead of reading the file; a tree
    whose stretch has not arrived yet is not :meth:`ready_for` (:meth:`span` would read the file)."""

    def __init__(self, drive: DriveLike, *, recover: bool = False, feed: TruthFeed | None = None) -> None:
        self._drive = drive_file(drive, recover)  # ``recover`` only for a path
        self._feed = feed
        self._fed = False  # whether the current pass takes the feed's batches
        self._source: Iterator[lf.PoseArrays] | None = None
        self._at_end = False
        self._last_ns = -1
        self._t = np.zeros(0)
        self._rot = np.zeros((0, 3, 3))
        self._pos = np.zeros((0, 3))
        self._dropped_to = -np.inf  # poses before this time have been let go of
        self.passes = 0

    @property
    def span_s(self) -> tuple[float, float] | None:
        """First and last time held, or None when empty."""
        return None if self._t.size == 0 else (float(self._t[0]), float(self._t[-1]))

    def _advance(self, t_first_s: float, t_ref_s: float, ahead_m: float) -> None:
        """Read on (or start again) until the window holds what a tree at ``t_ref_s`` needs, or
        the file ends. From a feed that holds too little yet: :class:`_NotYet`."""
        if (self._source is None and not self._fed) or t_first_s < self._dropped_to:
            self._restart()
        while not self._at_end and not self._covers(t_ref_s, ahead_m + AHEAD_MARGIN_M):
            self._read_batch(t_first_s - KEEP_BEFORE_S)

    def ready_for(self, t_first_s: float, t_ref_s: float, ahead_m: float) -> bool:
        """Whether :meth:`span` with these arguments can be answered now from what has arrived
        (always, without a feed): reads on as far as it can."""
        try:
            self._advance(t_first_s, t_ref_s, ahead_m)
        except _NotYet:
            return False
        return True

    def span(self, t_first_s: float, t_ref_s: float, ahead_m: float) -> TruthTrack | None:
        """The poses one tree needs, as a record of its own (a copy): from just before
        ``t_first_s`` until the track is ``ahead_m`` (plus a margin) past its ``t_ref_s``
        position, or to the end of the drive; None with fewer than two poses.

        It depends only on the tree and the file, not on the window's state, so a tree scores the
        same in any process.
        """
        try:
            self._advance(t_first_s, t_ref_s, ahead_m)
        except _NotYet:  # asked before the feed had it (see ready_for): the file has it
            self._to_file()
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
        """A pass from the beginning: the feed's on the first pass, the file's on any other."""
        self._fed = self.passes == 0 and self._feed is not None and not self._feed.abandoned
        if not self._fed and self._feed is not None:
            self._feed.abandon()  # its batches are no longer taken, so no longer kept
            self._feed = None
        self._source = None if self._fed else iter_truth(self._drive)
        self._at_end, self._last_ns, self._dropped_to = False, -1, -np.inf
        self._t, self._rot, self._pos = np.zeros(0), np.zeros((0, 3, 3)), np.zeros((0, 3))
        self.passes += 1

    def _to_file(self) -> None:
        """Leave the feed for a pass through the file from its start (every pass after the
        feed's first one is)."""
        self._restart()

    def _next_batch(self) -> lf.PoseArrays | None:
        """The pass's next batch, None at the drive's end; :class:`_NotYet` from a feed that has
        no batch now."""
        if not self._fed:
            assert self._source is not None
            return next(self._source, None)
        assert self._feed is not None
        batch = self._feed.take()
        if batch is not None or self._feed.ended:
            return batch
        if self._feed.abandoned:  # gave up: the file from the start (this pass's poses again)
            self._to_file()
            return self._next_batch()
        raise _NotYet

    def _read_batch(self, drop_before_s: float) -> None:
        """The next batch of poses onto the window; what lies before ``drop_before_s`` goes."""
        batch = self._next_batch()
        keep = self._t >= drop_before_s
        if not keep.all():
            self._dropped_to = max(self._dropped_to, drop_before_s)
        if batch is None:
            self._at_end = True
            batch = lf.PoseArrays(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)))
        # Sorted within the batch; stamps at or before the last one kept are left out (repeats, or
        # out of order across batches): the track keeps strictly increasing times.
        by_time = np.argsort(batch.stamp_ns, kind="stable")
        stamps = batch.stamp_ns[by_time]
        running = np.maximum.accumulate(np.concatenate([[self._last_ns], stamps]))
        fresh = by_time[stamps > running[:-1]]
        self._last_ns = int(running[-1])
        rot = (
            Rotation.from_quat(batch.quaternion_xyzw[fresh]).as_matrix()
            if fresh.size
            else np.zeros((0, 3, 3))
        )
        self._t = np.concatenate([self._t[keep], batch.stamp_ns[fresh] / _NS])
        self._rot = np.concatenate([self._rot[keep], rot])
        self._pos = np.concatenate([self._pos[keep], batch.translation[fresh]])
