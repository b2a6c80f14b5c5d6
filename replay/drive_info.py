"""What the replay needs from a drive's metadata records: mount, LiDAR model, site, distances.

The replay's record is :class:`DriveFacts`; :class:`recorder.info.DriveInfo` is the recorder's
``canopycorr info`` report (topics, rates, gaps), a different thing.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from canopycorr.frames import BODY_FRAME, LIDAR_FRAME, Transform, study_mount
from recorder import logformat as lf
from recorder.reading import drive_integrity, open_drive
from replay.errors import ReplayInputError


@dataclass(frozen=True)
class DriveFacts:
    """What the replay needs from the metadata records, and the drive's damage."""

    metadata: dict[str, dict[str, str]]
    mount: Transform
    lidar_model: str | None
    site: str | None
    nozzle_distances_m: tuple[float, ...] | None
    damage: tuple[str, ...] = ()
    """Damaged chunks and records a recover-mode read skips (offset, why, time span lost)."""


def drive_facts(
    path: str | Path, meta: dict[str, dict[str, str]], damage: tuple[str, ...] = ()
) -> DriveFacts:
    """The facts of metadata records ``meta`` (``path`` names the file in errors)."""
    mount_rec = meta.get(lf.METADATA_MOUNT, {})
    mount = study_mount()
    if lf.KEY_BASE_LINK_T_VELODYNE in mount_rec:
        try:
            m = np.asarray(json.loads(mount_rec[lf.KEY_BASE_LINK_T_VELODYNE]), dtype=np.float64).reshape(4, 4)
            mount = Transform(BODY_FRAME, LIDAR_FRAME, m[:3, :3], m[:3, 3])
        except (ValueError, TypeError) as exc:
            raise ReplayInputError(
                f"{path}: metadata {lf.METADATA_MOUNT}.{lf.KEY_BASE_LINK_T_VELODYNE} is not a 4x4 rigid "
                f"transform ({exc})"
            ) from exc
    distances: tuple[float, ...] | None = None
    if lf.KEY_NOZZLE_DISTANCES_M in mount_rec:
        try:
            distances = tuple(float(d) for d in json.loads(mount_rec[lf.KEY_NOZZLE_DISTANCES_M]))
        except (ValueError, TypeError) as exc:
            raise ReplayInputError(f"{path}: metadata nozzle_distances_m is not a list of numbers") from exc
    model = meta.get(lf.METADATA_LIDAR, {}).get(lf.KEY_MODEL) or None
    site = meta.get(lf.METADATA_RECORDING, {}).get(lf.KEY_SITE) or None
    return DriveFacts(meta, mount, model, site, distances, damage)


def read_drive_info(path: str | Path, *, recover: bool = False) -> DriveFacts:
    """Metadata of the drive: mount extrinsic, LiDAR model, site, distances, and its damage
    (:func:`recorder.reading.check_integrity`: plain mode refuses a file whose data-section CRC
    fails, recover mode lists what it will skip). The drive is opened once."""
    with open_drive(path, recover=recover) as drive:
        damage = drive_integrity(drive)
        meta = drive.metadata()
    return drive_facts(path, meta, damage)
