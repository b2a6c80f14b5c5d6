"""Read and decode a drive's rotations in a second process, handing scans over shared memory.

Decoding (MCAP read, decompression, velodyne-decoder) is about half of a replay's work; running it
beside the main process (which logs, cuts bands and finds trees) uses the second core. Scans travel
through a small ring of shared-memory slots (points, time offsets, intensities and rings written
once, copied out once), not through pickles, so a scan read here is the scan decoded there; only a
few scans are in flight, so memory stays bounded. An error in the reader comes back as the same
one-line message.

Started ahead (:class:`Decoding` with ``with_times``), the process first resolves the drive's
device times and hands them over, then decodes on them while the main process is still opening
the recording and building the timeline: it holds up to :data:`AHEAD_BYTES` of scans of its own
beyond the slots, so the core that would idle through the main process's start-up decodes ahead.
"""

from __future__ import annotations

import os
import queue
import signal
import threading
from collections import deque
from collections.abc import Iterator
from multiprocessing.context import BaseContext
from multiprocessing.shared_memory import SharedMemory
from pathlib import Path
from typing import Any

import numpy as np

from recorder import logformat as lf
from recorder.devicetime import LidarTimeBase
from recorder.stopping import STOP
from replay.errors import ReplayInputError
from replay.indexed import ChunkRows
from replay.lidar import LidarDecoder, Scan, iter_scans
from replay.messages import DriveFile, DriveLike, drive_file
from replay.process_context import context, release_queues, watch_parent
from replay.timebase import DriveTimes, drive_times
from replay.truth_stream import chunk_poses
from replay.truth_window import TruthFeed

SLOTS = 6
SLOT_POINTS = 160_000  # > a dual-return rotation at 300 RPM (about 116k points)
_BYTES_PER_POINT = 18  # x, y, z, dt as float32; intensity, ring as uint8


def _slot_views(shm: SharedMemory, slot: int, n: int) -> tuple[np.ndarray, ...]:
    """Points, time offsets, intensities and rings of the first ``n`` points of a slot."""
    base = slot * SLOT_POINTS * _BYTES_PER_POINT
    pts = np.ndarray((n, 3), np.float32, shm.buf, base)
    dt = np.ndarray((n,), np.float32, shm.buf, base + SLOT_POINTS * 12)
    intensity = np.ndarray((n,), np.uint8, shm.buf, base + SLOT_POINTS * 16)
    ring = np.ndarray((n,), np.uint8, shm.buf, base + SLOT_POINTS * 17)
    return pts, dt, intensity, ring


#: Decoded scans the decoding process may hold beyond its slots while this process is busy
#: elsewhere (opening the recording, building the timeline): its otherwise idle core decodes ahead.
AHEAD_BYTES = 128 * 2**20


def _hand_over(scan: Scan, shm: SharedMemory, free: Any, ready: Any, *, block: bool) -> bool:
    """Put one scan into a free slot (or whole, when it does not fit one); False when ``block``
    is off and no slot is free."""
    n = scan.points.shape[0]
    if n > SLOT_POINTS or scan.intensity is None or scan.ring is None:
        ready.put(("scan", scan))  # too big for a slot, or not decoded here: whole (rare)
        return True
    try:
        slot = free.get(block=block)
    except queue.Empty:
        return False
    pts, dt, intensity, ring = _slot_views(shm, slot, n)
    pts[...] = scan.points
    dt[...] = scan.dt_s
    intensity[...] = scan.intensity
    ring[...] = scan.ring
    ready.put(("slot", (slot, n, scan.index, scan.stamp_ns, scan.t0_s, scan.n_packets)))
    return True


#: Seconds of drive the truth is handed on ahead of the rotations decoded with it: a tree is
#: scored against the truth until its farthest nozzle passes it, 7.3 m (plus a margin) after its
#: scan, while the tree is found a few tree spacings after it. 12 s covers that down to about
#: 0.7 m/s; slower, a tree waits for its truth a little longer. The chunks read ahead meanwhile
#: hold their rotations' packets, about 1 MB a second of drive.
TRUTH_AHEAD_S = 12.0


def scans_and_truth(
    drive: DriveFile, *, model: str | None = None, time_base: LidarTimeBase | None = None
) -> Iterator[Scan | lf.PoseArrays] | None:
    """The whole drive's rotations, as :func:`replay.lidar.iter_scans` decodes them, and its
    truth poses, as :func:`replay.truth_stream.iter_truth` yields them, from one read of each
    chunk: a chunk's truth comes :data:`TRUTH_AHEAD_S` before its rotations. None without message
    indexes."""
    items = drive.messages_and_rows([lf.TOPIC_VELODYNE_PACKETS], [lf.TOPIC_TRUTH_POSE], ahead_s=TRUTH_AHEAD_S)
    if items is None:
        return None
    return _scans_and_truth(drive.path, items, LidarDecoder(model, time_base))


def _scans_and_truth(
    path: Path, items: Iterator[tuple[str, int, bytes] | ChunkRows], decoder: LidarDecoder
) -> Iterator[Scan | lf.PoseArrays]:
    index = 0
    for item in items:
        if isinstance(item, ChunkRows):
            poses = chunk_poses(path, item)
            if poses is not None:
                yield poses
            continue
        _, log_time, data = item
        try:
            msg = lf.decode_velodyne_scan(data)
        except lf.LogFormatError as exc:  # as iter_scans says it
            raise ReplayInputError(f"{path}: LiDAR message at log time {log_time} ns: {exc}") from exc
        yield decoder.decode(index, msg, log_time)
        index += 1


def _produce(
    shm_name: str,
    free: Any,
    ready: Any,
    drive: DriveFile,
    kwargs: dict[str, Any],
    parent_pid: int,
    with_times: bool,
    truth_out: Any = None,
) -> None:
    # Ctrl-C reaches the whole process group: the main process stops this one (and ends it when
    # the scans are closed), so it never dies with a traceback of its own half-way through a put.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch_parent(parent_pid)
    shm = SharedMemory(name=shm_name)
    pending: deque[Scan] = deque()
    try:
        if with_times:
            try:
                times = drive_times(drive)
            except Exception:  # the main process resolves them itself and says why
                ready.put(("times", None))
                return
            ready.put(("times", times))
            kwargs = {**kwargs, "time_base": times.lidar}
        held = 0
        items: Iterator[Scan | lf.PoseArrays] | None = None
        if truth_out is not None:
            items = scans_and_truth(drive, model=kwargs["model"], time_base=kwargs["time_base"])
            if items is None:
                truth_out.put(("none", None))  # none handed on: the main process reads it itself
        for scan in iter_scans(drive, **kwargs) if items is None else items:
            if isinstance(scan, lf.PoseArrays):
                # A queue of its own, never full: the truth goes on as soon as it is read, ahead of
                # the scans held (waiting for slots, it would trail them).
                truth_out.put(("truth", scan))
                continue
            pending.append(scan)
            held += scan.points.shape[0] * _BYTES_PER_POINT
            # Hand over what the free slots take now; hold the rest up to AHEAD_BYTES.
            while pending:
                if held > AHEAD_BYTES:
                    _hand_over(pending[0], shm, free, ready, block=True)
                elif not _hand_over(pending[0], shm, free, ready, block=False):
                    break
                held -= pending.popleft().points.shape[0] * _BYTES_PER_POINT
        if items is not None:
            truth_out.put(("end", None))
        while pending:
            _hand_over(pending.popleft(), shm, free, ready, block=True)
        ready.put(("end", None))
    except (ValueError, OSError) as exc:  # every reader error is a ValueError naming the problem
        while pending:  # the scans decoded before it come first, as they would one by one
            _hand_over(pending.popleft(), shm, free, ready, block=True)
        ready.put(("error", str(exc)))
    finally:
        shm.close()


_POLL_S = 0.5


def _next(ready: Any, proc: Any) -> tuple[str, Any]:
    """The reader's next message; a reader that died without a word is an error, not a hang."""
    while True:
        try:
            item: tuple[str, Any] = ready.get(timeout=_POLL_S)
            return item
        except queue.Empty:
            if proc.is_alive():
                continue
        try:  # what it sent just before it ended may still be on its way
            item = ready.get(timeout=_POLL_S)
            return item
        except queue.Empty:
            raise ReplayInputError(
                f"the decoding process exited with code {proc.exitcode} before the end of the drive"
            ) from None


class Decoding:
    """A decoding process, started on construction: with ``with_times`` it first resolves the
    drive's device times (:func:`replay.timebase.drive_times`) and decodes on their LiDAR time
    base, so it can start before this process has them; then its scans, in order."""

    def __init__(
        self,
        drive: DriveFile,
        *,
        start_ns: int | None = None,
        end_ns: int | None = None,
        model: str | None = None,
        time_base: LidarTimeBase | None = None,
        with_times: bool = False,
        with_truth: bool = False,
        ctx: BaseContext | None = None,
    ) -> None:
        ctx = ctx or context()
        self._with_times = with_times
        # The truth poses of the chunks it reads, handed on (the whole drive only: no window).
        self._truth = TruthFeed() if with_truth and start_ns is None and end_ns is None else None
        self._truth_taken = False
        self._times: DriveTimes | None = None
        self._times_read = not with_times
        self._shm = SharedMemory(create=True, size=SLOTS * SLOT_POINTS * _BYTES_PER_POINT)
        try:
            self._begin(ctx, drive, start_ns, end_ns, model, time_base, with_times)
        except BaseException:  # never a shared-memory segment left behind
            self._shm.close()
            self._shm.unlink()
            raise

    def _begin(
        self,
        ctx: BaseContext,
        drive: DriveFile,
        start_ns: int | None,
        end_ns: int | None,
        model: str | None,
        time_base: LidarTimeBase | None,
        with_times: bool,
    ) -> None:
        self._free = ctx.Queue()
        self._ready = ctx.Queue(maxsize=SLOTS + 2)
        for slot in range(SLOTS):
            self._free.put(slot)
        kwargs = {"start_ns": start_ns, "end_ns": end_ns, "model": model, "time_base": time_base}
        self._truth_in = ctx.Queue() if self._truth is not None else None
        args = (
            self._shm.name,
            self._free,
            self._ready,
            drive,
            kwargs,
            os.getpid(),
            with_times,
            self._truth_in,
        )
        self._proc = ctx.Process(target=_produce, args=args, daemon=True)  # type: ignore[attr-defined]
        self._closed = False
        self._start_error: BaseException | None = None
        # Starting waits for the fork server's imports: on a thread, so this process goes on with
        # its own start-up meanwhile (opening the recording) instead of waiting for them.
        self._starter = threading.Thread(target=self._start, name="decode-start", daemon=True)
        self._starter.start()

    def _start(self) -> None:
        try:
            self._proc.start()
        except BaseException as exc:  # said where the process is first needed
            self._start_error = exc

    def _started(self) -> None:
        self._starter.join()
        if self._start_error is not None:
            raise ReplayInputError(f"the decoding process did not start ({self._start_error})")

    def take_truth_feed(self) -> TruthFeed | None:
        """The feed of truth poses this process hands on, to its one reader (None: it forwards
        none, or the feed is taken already)."""
        if self._truth is None or self._truth_taken:
            return None
        self._truth_taken = True
        return self._truth

    def _take_truth(self, *, until_end: bool = False) -> None:
        """Move the truth batches that have arrived onto the feed; ``until_end``: all of them,
        waiting for the last (the scans have ended, so the truth has been read)."""
        q, feed = self._truth_in, self._truth
        if q is None or feed is None:
            return
        live = not (feed.ended or feed.abandoned)
        while True:
            try:
                kind, batch = _next(q, self._proc) if until_end and live else q.get_nowait()
            except queue.Empty:
                return
            if not live:  # given up on: still read, so that the process's queue never fills
                continue
            if kind == "truth":
                feed.add(batch)
                live = not feed.abandoned
            elif kind == "end":
                feed.end()
                return
            else:  # "none": nothing is handed on
                feed.abandon()
                live = False

    def times(self) -> DriveTimes | None:
        """The device times the process resolved (None: it could not; resolve them here)."""
        if not self._times_read:
            self._started()
            kind, payload = _next(self._ready, self._proc)
            if kind == "error":
                raise ReplayInputError(payload)
            self._times, self._times_read = payload, True
        return self._times

    def scans(self) -> Iterator[Scan]:
        """The decoded scans in order; the process ends when they do (or when this is closed)."""
        try:
            self._started()
            if self._with_times and self.times() is None:
                raise ReplayInputError("the decoding process could not resolve the device times")
            shm, free, ready = self._shm, self._free, self._ready
            while True:
                kind, payload = _next(ready, self._proc)
                if kind == "slot":
                    slot, n, index, stamp_ns, t0_s, n_packets = payload
                    pts, dt, intensity, ring = _slot_views(shm, slot, n)
                    scan = Scan(
                        index, stamp_ns, pts.copy(), t0_s, dt.copy(), n_packets, intensity.copy(), ring.copy()
                    )
                    del pts, dt, intensity, ring
                    free.put(slot)
                    yield scan
                elif kind == "scan":
                    yield payload
                elif kind == "error":
                    raise ReplayInputError(payload)
                else:
                    self._take_truth(until_end=True)
                    break
                self._take_truth()
        finally:
            self.close()

    def close(self) -> None:
        """End the process and free its shared memory (at once; again is a no-op)."""
        if self._closed:
            return
        self._closed = True
        if self._truth is not None:
            self._truth.abandon()  # a no-op once the drive's end has come
        with STOP.shielded("the decoding process"):
            try:
                self._starter.join()
                if self._proc.is_alive():
                    self._proc.terminate()
                if self._proc.pid is not None:
                    self._proc.join()
            finally:
                self._shm.close()
                self._shm.unlink()
                queues = (
                    (self._free, self._ready)
                    if self._truth_in is None
                    else (self._free, self._ready, self._truth_in)
                )
                release_queues(*queues)  # nothing reads or writes them any more


def scans_in_worker(
    drive: DriveLike,
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    recover: bool = False,
    model: str | None = None,
    ctx: BaseContext | None = None,
    time_base: LidarTimeBase | None = None,
) -> Iterator[Scan]:
    """Like :func:`replay.lidar.iter_scans`, decoded in a child process (which reads through the
    drive's record, not parsing its summary again); ``recover`` only for a path."""
    f = drive_file(drive, recover)
    decoding = None
    try:
        with STOP.shielded("the decoding process"):  # a stop is raised once it is held, below
            decoding = Decoding(
                f, start_ns=start_ns, end_ns=end_ns, model=model, time_base=time_base, ctx=ctx
            )
        yield from decoding.scans()
    finally:
        if decoding is not None:
            decoding.close()
