"""Import a ROS 2 bag (sqlite3 or mcap storage) with VLP-16 scans and, if present, Imu and NavSatFix.

* ``velodyne_msgs/msg/VelodyneScan``: every packet kept byte for byte with its stamp. By default each
  scan is written as it is (the bag's rotation cut, its header stamp, the bag's receive time as
  ``log_time``); ``resplit=True`` re-cuts rotations where the block-0 azimuth wraps.
* ``sensor_msgs/msg/Imu`` (orientation read as ``R_world_body``, ENU/FLU per REP 103) becomes an
  :class:`InsSolution` with the most recent ``sensor_msgs/msg/NavSatFix`` position (NaN before the
  first fix). Without an Imu topic, each NavSatFix becomes a solution with NaN attitude.

Bags whose storage carries no message definitions (sqlite3) are read with the ROS 2 Humble type
store plus the velodyne_msgs definitions of :mod:`recorder.logformat`.
"""

from __future__ import annotations

import math
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from canopycorr.frames import matrix_to_attitude
from recorder import logformat as lf
from recorder import metadata as md
from recorder.errors import RecorderError
from recorder.records import InsSolution
from recorder.writer import DriveWriter

MSGTYPE_SCAN = "velodyne_msgs/msg/VelodyneScan"
MSGTYPE_IMU = "sensor_msgs/msg/Imu"
MSGTYPE_FIX = "sensor_msgs/msg/NavSatFix"
INS_PROTOCOL_ROS = "ros2 sensor_msgs"


class BagError(RecorderError):
    """A bag that cannot be imported (names the bag and what is wrong)."""


@dataclass
class BagImportReport:
    """What a bag import read and wrote."""

    source: Path
    output: Path
    scans_read: int = 0
    lidar_packets: int = 0
    imu_messages: int = 0
    fix_messages: int = 0
    ins_solutions: int = 0
    rotations: int = 0
    topics: dict[str, str] = field(default_factory=dict)


def _stamp_ns(t: Any) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def _typestore() -> Any:
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(lf.MSGDEF_VELODYNE_SCAN, lf.SCHEMA_VELODYNE_SCAN))
    return store


def _imu_attitude(msg: Any, where: str) -> tuple[float, float, float]:
    """(roll, pitch, yaw) degrees of an Imu orientation (``R_world_body``); NaN when it is unknown.

    REP 145: ``orientation_covariance[0] == -1`` means the message carries no orientation.
    """
    if float(msg.orientation_covariance[0]) == -1.0:
        return math.nan, math.nan, math.nan
    q = msg.orientation
    quat = np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
    norm = float(np.linalg.norm(quat))
    if not np.isfinite(quat).all() or abs(norm - 1.0) > 1e-3:
        raise BagError(f"{where}: orientation {quat.tolist()} is not a unit quaternion (norm {norm:.6g})")
    roll, pitch, yaw = matrix_to_attitude(Rotation.from_quat(quat).as_matrix())
    return float(roll), float(pitch), float(yaw)


def _deserialised(reader: AnyReader, conns: list[Any], bag: Path) -> Iterator[tuple[Any, int, Any]]:
    """(connection, bag time ns, message) in bag order; a storage or CDR failure is a :class:`BagError`."""
    index = 0
    topic = ""
    try:
        for conn, t_ns, raw in reader.messages(connections=conns):
            topic = conn.topic
            yield conn, t_ns, reader.deserialize(raw, conn.msgtype)
            index += 1
    except (AnyReaderError, SerdeError, sqlite3.Error, OSError, ValueError, KeyError) as e:
        where = f"message {index}" + (f" ({topic})" if topic else "")
        raise BagError(f"{bag}: {where} cannot be read ({type(e).__name__}: {e})") from None
    except Exception as e:
        where = f"message {index}" + (f" ({topic})" if topic else "")
        raise BagError(f"{bag}: {where} cannot be read ({type(e).__name__}: {e})") from None


def import_rosbag(
    bag: str | Path,
    out: str | Path,
    *,
    resplit: bool = False,
    compression: str = "zstd",
    progress: bool = False,
    site: str = "",
) -> BagImportReport:
    """Write the scans (and INS) of a ROS 2 bag to the drive ``out`` (records: :mod:`recorder.metadata`)."""
    bag, out = Path(bag), Path(out)
    if not bag.exists():
        raise BagError(f"{bag}: no such bag")
    report = BagImportReport(bag, out)
    try:
        reader = AnyReader([bag], default_typestore=_typestore())
        reader.open()
    except Exception as e:  # rosbags raises what its parsers meet on a damaged or cut-off bag
        raise BagError(f"{bag}: cannot open as a ROS 2 bag ({type(e).__name__}: {e})") from None
    try:
        conns = [c for c in reader.connections if c.msgtype in (MSGTYPE_SCAN, MSGTYPE_IMU, MSGTYPE_FIX)]
        report.topics = {c.topic: c.msgtype for c in conns}
        if not any(c.msgtype == MSGTYPE_SCAN for c in conns):
            found = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
            raise BagError(f"{bag}: no {MSGTYPE_SCAN} topic (found: {', '.join(found) or 'nothing'})")
        has_imu = any(c.msgtype == MSGTYPE_IMU for c in conns)
        has_ins = has_imu or any(c.msgtype == MSGTYPE_FIX for c in conns)
        config = {"bag": bag.name, "resplit": resplit, "topics": report.topics, "compression": compression}
        metadata = md.drive_records(
            md.recording_record(md.SOURCE_ROSBAG, config, site=site),
            md.lidar_record("VLP16", model_source="default (ROS 2 bags carry no model)"),
            ins=md.ins_record(INS_PROTOCOL_ROS) if has_ins else None,
        )
        total = sum(c.msgcount for c in conns)
        lat = lon = alt = math.nan
        with DriveWriter(out, metadata=metadata, compression=compression) as w:
            messages = _deserialised(reader, conns, bag)
            for conn, t_ns, msg in tqdm(messages, total=total, disable=not progress):
                if conn.msgtype == MSGTYPE_SCAN:
                    stamps = [_stamp_ns(p.stamp) for p in msg.packets]
                    packets = [np.asarray(p.data, dtype=np.uint8).tobytes() for p in msg.packets]
                    report.scans_read += 1
                    report.lidar_packets += len(packets)
                    if resplit:
                        for s, p in zip(stamps, packets, strict=True):
                            w.write_lidar_packet(s, p)
                    else:
                        w.write_velodyne_scan(t_ns, _stamp_ns(msg.header.stamp), stamps, packets)
                elif conn.msgtype == MSGTYPE_FIX:
                    report.fix_messages += 1
                    lat, lon, alt = float(msg.latitude), float(msg.longitude), float(msg.altitude)
                    if not has_imu:
                        nan = math.nan
                        w.write_ins_solution(
                            t_ns, InsSolution(_stamp_ns(msg.header.stamp), nan, nan, nan, lat, lon, alt)
                        )
                        report.ins_solutions += 1
                else:
                    report.imu_messages += 1
                    where = f"{bag}: {conn.topic} message {report.imu_messages}"
                    roll, pitch, yaw = _imu_attitude(msg, where)
                    sol = InsSolution(_stamp_ns(msg.header.stamp), roll, pitch, yaw, lat, lon, alt)
                    w.write_ins_solution(t_ns, sol)
                    report.ins_solutions += 1
        report.rotations = w.rotations_written
    finally:
        reader.close()
    return report
