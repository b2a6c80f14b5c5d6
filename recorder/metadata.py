"""The metadata records a drive starts with (docs/log-format.md), built in one place for every source.

Values are strings; structured values are JSON strings. :class:`recorder.writer.DriveWriter` adds
the log format version, the software version and the creation time to ``canopycorr.recording``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence

from canopycorr.frames import INS_FRAME, LIDAR_FRAME, Transform, study_mount
from canopycorr.timeline import STUDY_DISTANCES_M
from recorder import logformat as lf

SOURCE_LIVE = "live"
SOURCE_PCAP = "pcap"
SOURCE_ROSBAG = "rosbag"

Records = dict[str, dict[str, str]]


def recording_record(source: str, config: Mapping[str, object], *, site: str = "") -> dict[str, str]:
    """``canopycorr.recording``: where the drive came from, the site and the effective configuration."""
    return {
        lf.KEY_SOURCE: source,
        lf.KEY_SITE: site,
        lf.KEY_CONFIG: json.dumps(dict(config), sort_keys=True),
    }


def lidar_record(
    model: str, *, return_mode: str = "", model_source: str = "", product_id: int | None = None
) -> dict[str, str]:
    """``canopycorr.lidar``: the sensor model, how it was decided, and the return mode when known."""
    record = {lf.KEY_MODEL: model, lf.KEY_FRAME_ID: LIDAR_FRAME}
    if return_mode:
        record[lf.KEY_RETURN_MODE] = return_mode
    if model_source:
        record[lf.KEY_MODEL_SOURCE] = model_source
    if product_id is not None:
        record[lf.KEY_PRODUCT_ID] = f"0x{product_id:02x}"
    return record


def ins_record(protocol: str) -> dict[str, str]:
    """``canopycorr.ins``: the INS protocol and the attitude convention of ``/ins/solution``."""
    return {
        lf.KEY_PROTOCOL: protocol,
        lf.KEY_FRAME_ID: INS_FRAME,
        lf.KEY_ATTITUDE_CONVENTION: lf.ATTITUDE_CONVENTION,
    }


def mount_record(
    mount: Transform | None = None, distances_m: Sequence[float] = STUDY_DISTANCES_M
) -> dict[str, str]:
    """``canopycorr.mount``: ``base_link_T_velodyne`` (default the study's mount) and nozzle distances."""
    transform = mount if mount is not None else study_mount()
    return {
        lf.KEY_BASE_LINK_T_VELODYNE: json.dumps(transform.as_matrix().tolist()),
        lf.KEY_NOZZLE_DISTANCES_M: json.dumps([float(d) for d in distances_m]),
    }


def drive_records(
    recording: dict[str, str],
    lidar: dict[str, str],
    *,
    ins: dict[str, str] | None = None,
    mount: Transform | None = None,
    distances_m: Sequence[float] = STUDY_DISTANCES_M,
) -> Records:
    """Every record a recorded or imported drive starts with (``ins`` only when there is an INS)."""
    records: Records = {lf.METADATA_RECORDING: recording, lf.METADATA_LIDAR: lidar}
    if ins is not None:
        records[lf.METADATA_INS] = ins
    records[lf.METADATA_MOUNT] = mount_record(mount, distances_m)
    return records
