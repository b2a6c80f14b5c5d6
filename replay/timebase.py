"""The drive's device time, resolved at replay from the raw bytes the log keeps.

Position packets (``/velodyne_position``) give the VLP-16's GPS hour and date when PPS is locked;
a free-running VLP-16 is mapped through the lower envelope of its receive delays (one extra pass
over the rotations' packet stamps, no point decoding). The INS is read on its GPS time, its week
taken from the LiDAR's ``$GPRMC`` date when there is one. What could not be resolved from the
devices, and an INS that does not cover the LiDAR's time, is said in one line each
(:attr:`DriveTimes.notes`). Rules: ``docs/log-format.md``, "Clocks".
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from recorder import logformat as lf
from recorder.devicetime import (
    METHOD_ENVELOPE,
    METHOD_HOST,
    NO_INS_NOTE,
    LidarTimeBase,
    PositionAnchors,
    coverage_note,
    lidar_time_base,
    position_anchors,
)
from recorder.fieldstatus import warning_summary
from replay.errors import NoInsError, ReplayInputError
from replay.ins import InsSamples, read_ins
from replay.messages import DriveFile, DriveLike, drive_file

_NS = 1_000_000_000


@dataclass(frozen=True)
class DriveTimes:
    """The LiDAR time base, the INS samples on device time (None: no INS) and what to say."""

    lidar: LidarTimeBase
    ins: InsSamples | None
    lidar_range_ns: tuple[int, int] | None
    notes: tuple[str, ...] = field(default_factory=tuple)


def read_anchors(drive: DriveFile) -> tuple[PositionAnchors, tuple[str, ...]]:
    """GPS anchors from the drive's position packets, and in the same pass what a live
    recording's status line warned about (``/recorder/status``, each warning once)."""
    seconds: list[tuple[str, ...]] = []

    def packets() -> Iterator[tuple[int, bytes]]:
        for raw in drive.messages([lf.TOPIC_VELODYNE_POSITION, lf.TOPIC_RECORDER_STATUS]):
            try:
                if raw.topic == lf.TOPIC_RECORDER_STATUS:
                    seconds.append(lf.decode_recorder_status(raw.data).warnings)
                    continue
                pkt = lf.decode_raw_packet(raw.data)
            except lf.LogFormatError:
                continue
            yield pkt.receive_ns, pkt.data

    anchors = position_anchors(packets())
    return anchors, warning_summary(seconds)


def read_data_stamps(drive: DriveFile) -> tuple[np.ndarray, np.ndarray]:
    """Every data packet's top-of-hour stamp (us) and receive time (ns), in log order."""
    path = drive.path
    toh: list[int] = []
    recv: list[np.ndarray] = []
    for raw in drive.messages([lf.TOPIC_VELODYNE_PACKETS]):
        try:
            msg = lf.decode_velodyne_scan(raw.data)
        except lf.LogFormatError as exc:
            raise ReplayInputError(f"{path}: LiDAR message at log time {raw.log_time_ns} ns: {exc}") from exc
        toh.extend(lf.vlp16_top_of_hour_us(p) for p in msg.packets)
        recv.append(np.asarray(msg.packet_stamps_ns, dtype=np.int64))
    stamps = np.concatenate(recv) if recv else np.zeros(0, dtype=np.int64)
    return np.asarray(toh, dtype=np.int64), stamps


def drive_times(drive: DriveLike, *, recover: bool = False) -> DriveTimes:
    """Resolve the drive's device times (see the module docstring); ``recover`` is used only
    when ``drive`` is a path."""
    f = drive_file(drive, recover)
    anchors, warned = read_anchors(f)
    notes: list[str] = []
    ins: InsSamples | None
    lidar_range: tuple[int, int] | None
    if anchors.locked:
        reference = lidar_time_base(anchors, np.zeros(0, np.int64), np.zeros(0, np.int64))
        try:
            ins = read_ins(f, reference=reference)
        except NoInsError:
            ins = None
        base = reference
        lidar_range = (int(anchors.device_ns[0]), int(anchors.device_ns[-1]))
    else:
        try:
            ins = read_ins(f)
        except NoInsError:
            ins = None
        toh, recv = read_data_stamps(f)
        base = lidar_time_base(
            anchors, toh, recv, None if ins is None else ins.t_ns, None if ins is None else ins.receive_ns
        )
        resolved = base.resolve(toh, recv) if toh.size else toh
        lidar_range = (int(resolved.min()), int(resolved.max())) if resolved.size else None
        if base.method in (METHOD_ENVELOPE, METHOD_HOST) and toh.size:
            states = ", ".join(anchors.pps_states) or "no position packets"
            notes.append(
                f"VLP-16 clock not GPS-locked (PPS {states}): its stamps are mapped through the "
                f"{'host clock and the INS' if base.method == METHOD_ENVELOPE else 'host clock alone'} "
                f"(offset {base.free_offset_ns / _NS:+.3f} s; delivery spread "
                f"{base.uncertainty_s * 1e3:.2f} ms, plus the links' unknown fixed latencies)"
            )
    if warned:
        notes.append(f"the recorder warned while recording: {'; '.join(warned)}")
    if ins is None:
        notes.append(NO_INS_NOTE)
    elif lidar_range is not None:
        note = coverage_note(lidar_range, (int(ins.t_ns.min()), int(ins.t_ns.max())))
        if note:
            notes.append(note)
    return DriveTimes(base, ins, lidar_range, tuple(notes))
