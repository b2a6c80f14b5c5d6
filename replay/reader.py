"""Stream a recorded drive: LiDAR rotations with per-point times, the INS timeline, the truth track.

Memory stays bounded whatever the drive's length: rotations are read one MCAP message at a time,
decoded and handed on. Only the INS stream (about 50 rows a second) and, for simulated drives,
the truth poses are held whole. Every time handed to the method library is **device time** (UTC,
float64 seconds), never the host's receive time.

This module gathers the readers under one name; each lives in a module of its own:
:mod:`replay.messages` (the file record, messages, payload rows), :mod:`replay.lidar` (scans and
the decoder), :mod:`replay.ins` (INS samples, timeline), :mod:`replay.truth_stream` (truth
poses), :mod:`replay.drive_info` (metadata facts). A replay reads through
:class:`replay.source.DriveSource`, which opens the drive once.
"""

from __future__ import annotations

from pathlib import Path

from recorder import logformat as lf
from recorder.reading import DriveReadError, open_drive
from replay.drive_info import DriveFacts, drive_facts, read_drive_info
from replay.errors import NoInsError, ReplayInputError
from replay.ins import ODOMETER_STEP_M, InsSamples, build_timeline, read_ins
from replay.lidar import (
    HDL32E_PRODUCT_ID,
    VLP16_PRODUCT_ID,
    LidarDecoder,
    ModelChoice,
    Scan,
    TimeRange,
    _scan_from_pieces,
    choose_model,
    is_decoder_model,
    iter_scans,
    lidar_time_bounds,
    window_ns,
)
from replay.messages import DriveFile, RawMessage, drive_file, iter_messages
from replay.truth_stream import TRUTH_BATCH, TruthTrack, iter_truth, read_truth


def lidar_message_count(path: str | Path, *, recover: bool = False) -> int | None:
    """Rotations in the file from the summary (None when unknown: recover mode, no summary).

    It opens the drive, so a file that cannot be read fails here with its :class:`DriveReadError`.
    """
    with open_drive(path, recover=True if recover else None) as drive:
        if drive.recover:
            return None
        return drive.message_counts().get(lf.TOPIC_VELODYNE_PACKETS, 0)


__all__ = [
    "HDL32E_PRODUCT_ID",
    "ODOMETER_STEP_M",
    "TRUTH_BATCH",
    "VLP16_PRODUCT_ID",
    "DriveFacts",
    "DriveFile",
    "DriveReadError",
    "InsSamples",
    "LidarDecoder",
    "ModelChoice",
    "NoInsError",
    "RawMessage",
    "ReplayInputError",
    "Scan",
    "TimeRange",
    "TruthTrack",
    "_scan_from_pieces",
    "build_timeline",
    "choose_model",
    "drive_facts",
    "drive_file",
    "is_decoder_model",
    "iter_messages",
    "iter_scans",
    "iter_truth",
    "lidar_message_count",
    "lidar_time_bounds",
    "read_drive_info",
    "read_ins",
    "read_truth",
    "window_ns",
]
