"""The simulator's truth poses (``/truth/pose``) read from a drive, a batch at a time.

Checked as they are decoded: a pose that is no rotation or not finite names its log time.
Scoring against them is :mod:`replay.truth`; the lazy window around the trees
:mod:`replay.truth_window`.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from recorder import logformat as lf
from replay.errors import ReplayInputError
from replay.indexed import ChunkRows
from replay.messages import DriveFile, DriveLike, drive_file

FloatArray = NDArray[np.float64]
_NS = 1_000_000_000


@dataclass(frozen=True)
class TruthTrack:
    """The simulator's true base_link poses in the world (``/truth/pose``), sorted by time."""

    t_s: FloatArray
    rotation: FloatArray
    translation: FloatArray


#: Truth poses decoded at a time when the file has no message indexes (5 s at 200 Hz).
TRUTH_BATCH = 1000


def iter_truth(drive: DriveLike, *, recover: bool = False) -> Iterator[lf.PoseArrays]:
    """The truth poses (``/truth/pose``) in file order, a batch at a time: a chunk's worth through
    the message indexes (decoded as byte rows), else ``TRUTH_BATCH`` messages read one by one.

    A message that does not decode is a :class:`ReplayInputError` naming the topic and its log
    time. ``recover`` is used only when ``drive`` is a path.
    """
    f = drive_file(drive, recover)
    path = f.path
    chunks = f.rows([lf.TOPIC_TRUTH_POSE])
    if chunks is None:
        yield from _iter_truth_messages(f)
        return
    for chunk in chunks:
        poses = chunk_poses(path, chunk)
        if poses is not None:
            yield poses


def chunk_poses(path: str | Path, chunk: ChunkRows) -> lf.PoseArrays | None:
    """One chunk's truth poses in log-time order, as :func:`iter_truth` yields them (None: the
    chunk holds none). Groups of other topics in the chunk are left alone, so a reader that reads
    the chunk for its own topics hands on the truth without decompressing the chunk again."""
    parts = [
        (g, _decode_poses(path, g.log_time_ns, g.rows))
        for g in chunk.groups
        if g.topic == lf.TOPIC_TRUTH_POSE
    ]
    if not parts:
        return None
    order = np.argsort(np.concatenate([g.order for g, _ in parts]), kind="stable")
    return lf.PoseArrays(
        np.concatenate([a.stamp_ns for _, a in parts])[order],
        np.concatenate([a.translation for _, a in parts])[order],
        np.concatenate([a.quaternion_xyzw for _, a in parts])[order],
    )


def _iter_truth_messages(drive: DriveFile) -> Iterator[lf.PoseArrays]:
    path = drive.path
    payloads: list[bytes] = []
    times: list[int] = []
    for m in drive.messages([lf.TOPIC_TRUTH_POSE]):
        payloads.append(m.data)
        times.append(m.log_time_ns)
        if len(payloads) >= TRUTH_BATCH:
            yield _decode_poses(path, times, payloads)
            payloads, times = [], []
    if payloads:
        yield _decode_poses(path, times, payloads)


def _decode_poses(
    path: str | Path, log_times: Sequence[int] | NDArray[np.int64], rows: NDArray[np.uint8] | list[bytes]
) -> lf.PoseArrays:
    """Equal-length byte rows or any payloads, decoded at once; a bad one named by its log time."""
    try:
        poses = (
            lf.decode_pose_stamped_batch(rows)
            if isinstance(rows, list)
            else lf.decode_pose_stamped_rows(rows)
        )
    except lf.BatchDecodeError as exc:
        t = int(log_times[exc.index])
        raise ReplayInputError(f"{path}: {lf.TOPIC_TRUTH_POSE} at log time {t} ns: {exc.error}") from exc
    # checked here, before scipy sees them: a zero or non-finite quaternion is no rotation
    q = poses.quaternion_xyzw
    norm = np.linalg.norm(q, axis=1) if q.size else np.zeros(0)
    bad = ~(np.isfinite(q).all(axis=1) & (np.abs(norm - 1.0) <= 1e-3)) | ~np.isfinite(poses.translation).all(
        axis=1
    )
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ReplayInputError(
            f"{path}: {lf.TOPIC_TRUTH_POSE} at log time {int(log_times[i])} ns: pose.orientation "
            f"{q[i].tolist()} is not a unit quaternion (norm {norm[i]:.6g}) or pose.position "
            f"{poses.translation[i].tolist()} is not finite"
        )
    return poses


def read_truth(drive: DriveLike, *, recover: bool = False) -> TruthTrack | None:
    """True base_link poses from ``/truth/pose`` (simulated drives), sorted by header stamp
    (stable), or None when absent."""
    batches = list(iter_truth(drive, recover=recover))
    if not batches:
        return None
    t = np.concatenate([b.stamp_ns for b in batches])
    order = np.argsort(t, kind="stable")
    q = np.concatenate([b.quaternion_xyzw for b in batches])[order]
    rot = Rotation.from_quat(q).as_matrix()  # all at once, not one per message
    return TruthTrack(t[order] / _NS, rot, np.concatenate([b.translation for b in batches])[order])
