"""Read and decode a drive's rotations in a second process, handing scans over shared memory.

Decoding (MCAP read, decompression, velodyne-decoder) is about half of a replay's work; running it
beside the main process (which logs, cuts bands and finds trees) uses the second core. Scans travel
through a small ring of shared-memory slots (points, time offsets, intensities and rings written
once, copied out once), not through pickles, so a scan read here is the scan decoded there; only a
few scans are in flight, so memory stays bounded. An error in the reader comes back as the same
one-line message.
"""

from __future__ import annotations

import os
import queue
import signal
from collections.abc import Iterator
from multiprocessing.context import BaseContext
from multiprocessing.shared_memory import SharedMemory
from typing import Any

import numpy as np

from recorder.devicetime import LidarTimeBase
from replay.errors import ReplayInputError
from replay.lidar import Scan, iter_scans
from replay.messages import DriveFile, DriveLike, drive_file
from replay.process_context import context, watch_parent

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


def _produce(
    shm_name: str, free: Any, ready: Any, drive: DriveFile, kwargs: dict[str, Any], parent_pid: int
) -> None:
    # Ctrl-C reaches the whole process group: the main process stops this one (and ends it when
    # the scans are closed), so it never dies with a traceback of its own half-way through a put.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch_parent(parent_pid)
    shm = SharedMemory(name=shm_name)
    try:
        for scan in iter_scans(drive, **kwargs):
            n = scan.points.shape[0]
            if n > SLOT_POINTS or scan.intensity is None or scan.ring is None:
                ready.put(("scan", scan))  # too big for a slot, or not decoded here: whole (rare)
                continue
            slot = free.get()
            pts, dt, intensity, ring = _slot_views(shm, slot, n)
            pts[...] = scan.points
            dt[...] = scan.dt_s
            intensity[...] = scan.intensity
            ring[...] = scan.ring
            ready.put(("slot", (slot, n, scan.index, scan.stamp_ns, scan.t0_s, scan.n_packets)))
        ready.put(("end", None))
    except (ValueError, OSError) as exc:  # every reader error is a ValueError naming the problem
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
    ctx = ctx or context()
    shm = SharedMemory(create=True, size=SLOTS * SLOT_POINTS * _BYTES_PER_POINT)
    free = ctx.Queue()
    ready = ctx.Queue(maxsize=SLOTS + 2)
    for slot in range(SLOTS):
        free.put(slot)
    kwargs = {
        "start_ns": start_ns,
        "end_ns": end_ns,
        "model": model,
        "time_base": time_base,
    }
    proc = ctx.Process(target=_produce, args=(shm.name, free, ready, f, kwargs, os.getpid()), daemon=True)  # type: ignore[attr-defined]
    proc.start()
    try:
        while True:
            kind, payload = _next(ready, proc)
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
                break
    finally:
        if proc.is_alive():
            proc.terminate()
        proc.join()
        shm.close()
        shm.unlink()
