"""Per-message CDR codecs: encode and decode each message type of the format.

The encoders are hand-packed for speed; their bytes are identical to those of the generic ROS 2
CDR serializer (little-endian CDR, alignment counted from the end of the 4-byte encapsulation
header). Decoders raise :class:`~recorder.cdr.LogFormatError` naming the field and offset.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from canopycorr.frames import BODY_FRAME, INS_FRAME, LIDAR_FRAME, WORLD_FRAME, attitude_to_matrix
from recorder.cdr import (
    F64,
    I8,
    I32,
    I64,
    NS_PER_S,
    STAMP,
    U16,
    U32,
    U64,
    CdrReader,
    CdrWriter,
    LogFormatError,
)
from recorder.logformat.messages import (
    COVARIANCE_TYPE_DIAGONAL_KNOWN,
    COVARIANCE_TYPE_UNKNOWN,
    NAVSAT_SERVICE_GPS,
    NAVSAT_STATUS_FIX,
    NAVSAT_STATUS_NO_FIX,
    ImuMsg,
    NavSatFixMsg,
    PoseMsg,
    RawPacketMsg,
    RecorderStats,
    RecorderStatus,
    StreamStats,
    VelodyneScanMsg,
)
from recorder.logformat.names import (
    SCHEMA_IMU,
    SCHEMA_INS_SOLUTION,
    SCHEMA_NAVSATFIX,
    SCHEMA_POSE_STAMPED,
    SCHEMA_PRESCRIPTION,
    SCHEMA_RAW_PACKET,
    SCHEMA_RECORDER_STATS,
    SCHEMA_RECORDER_STATUS,
    SCHEMA_VELODYNE_SCAN,
)
from recorder.logformat.prescription import decode_prescription
from recorder.protocols.vlp16 import DATA_SIZE as VLP16_DATA_SIZE
from recorder.records import InsSolution


# --- velodyne_msgs ---------------------------------------------------------------------------------
def encode_velodyne_scan(
    stamp_ns: int, packet_stamps_ns: Sequence[int], packets: Sequence[bytes], frame_id: str = LIDAR_FRAME
) -> bytes:
    """``velodyne_msgs/msg/VelodyneScan``: header + one VelodynePacket (receive stamp, 1206 bytes) each."""
    if len(packet_stamps_ns) != len(packets):
        raise ValueError(f"{len(packets)} packets but {len(packet_stamps_ns)} stamps")
    out = CdrWriter()
    out.header(stamp_ns, frame_id)
    out.pack(U32, 4, len(packets))
    buf = out.buf
    pack_time = STAMP.pack
    for i, (t, data) in enumerate(zip(packet_stamps_ns, packets, strict=True)):
        if len(data) != VLP16_DATA_SIZE:
            raise ValueError(
                f"packet {i}: {len(data)} bytes, a VelodynePacket holds exactly {VLP16_DATA_SIZE}"
            )
        pad = (-(len(buf) - 4)) % 4
        if pad:
            buf += b"\x00" * pad
        sec, nsec = divmod(int(t), NS_PER_S)
        buf += pack_time(sec, nsec)
        buf += data
    return bytes(buf)


def decode_velodyne_scan(data: bytes) -> VelodyneScanMsg:
    """Inverse of :func:`encode_velodyne_scan` (also reads scans written by the ROS velodyne driver)."""
    r = CdrReader(data, SCHEMA_VELODYNE_SCAN)
    stamp_ns, frame_id = r.header()
    (count,) = r.unpack(U32, 4, "packets.length")
    stamps = np.empty(count, dtype=np.int64)
    packets: list[bytes] = []
    mv = memoryview(data)
    unpack_time = STAMP.unpack_from
    pos = r.offset
    end = len(data)
    for i in range(count):
        pos += (-(pos - 4)) % 4
        if pos + 8 + VLP16_DATA_SIZE > end:
            raise LogFormatError(
                f"{SCHEMA_VELODYNE_SCAN}: packet {i} of {count} truncated at offset {pos} "
                f"(message {end} bytes)"
            )
        sec, nsec = unpack_time(data, pos)
        stamps[i] = sec * NS_PER_S + nsec
        packets.append(bytes(mv[pos + 8 : pos + 8 + VLP16_DATA_SIZE]))
        pos += 8 + VLP16_DATA_SIZE
    return VelodyneScanMsg(stamp_ns, frame_id, stamps, packets)


# --- canopycorr_msgs/RawPacket ---------------------------------------------------------------------
def encode_raw_packet(
    stamp_ns: int, receive_ns: int, protocol: str, payload: bytes, frame_id: str = ""
) -> bytes:
    """``canopycorr_msgs/msg/RawPacket``: bytes as received, with device and receive stamps."""
    out = CdrWriter()
    out.header(stamp_ns, frame_id)
    out.time(receive_ns)
    out.string(protocol)
    out.bytes_seq(bytes(payload))
    return out.done()


def decode_raw_packet(data: bytes) -> RawPacketMsg:
    """Inverse of :func:`encode_raw_packet`."""
    r = CdrReader(data, SCHEMA_RAW_PACKET)
    stamp_ns, frame_id = r.header()
    receive_ns = r.time("receive_stamp")
    protocol = r.string("protocol")
    payload = r.bytes_seq("data")
    return RawPacketMsg(stamp_ns, frame_id, receive_ns, protocol, payload)


# --- canopycorr_msgs/InsSolution -------------------------------------------------------------------
def encode_ins_solution(sol: InsSolution, frame_id: str = INS_FRAME) -> bytes:
    """``canopycorr_msgs/msg/InsSolution`` of a decoded INS solution."""
    out = CdrWriter()
    out.header(sol.device_time_ns, frame_id)
    out.pack(I64, 8, int(sol.device_time_ns))
    out.pack(I64, 8, int(sol.gps_ms_of_week))
    out.f64s(
        (
            sol.roll_deg,
            sol.pitch_deg,
            sol.yaw_deg,
            sol.latitude_deg,
            sol.longitude_deg,
            sol.altitude_m,
            *tuple(sol.velocity_enu_mps),
        )
    )
    out.pack(I32, 4, int(sol.status))
    out.f64s((sol.roll_std_deg, sol.pitch_std_deg, sol.yaw_std_deg, *sol.position_std_m))
    return out.done()


def decode_ins_solution(data: bytes) -> InsSolution:
    """Inverse of :func:`encode_ins_solution`."""
    r = CdrReader(data, SCHEMA_INS_SOLUTION)
    r.header()
    (device_ns,) = r.unpack(I64, 8, "device_time_ns")
    (ms_of_week,) = r.unpack(I64, 8, "gps_ms_of_week")
    roll, pitch, yaw, lat, lon, alt, ve, vn, vu = r.f64s(9, "attitude/position/velocity")
    (status,) = r.unpack(I32, 4, "status")
    rs, ps, ys, sx, sy, sz = r.f64s(6, "standard deviations")
    return InsSolution(
        device_time_ns=device_ns,
        roll_deg=roll,
        pitch_deg=pitch,
        yaw_deg=yaw,
        latitude_deg=lat,
        longitude_deg=lon,
        altitude_m=alt,
        velocity_enu_mps=(ve, vn, vu),
        gps_ms_of_week=ms_of_week,
        status=status,
        roll_std_deg=rs,
        pitch_std_deg=ps,
        yaw_std_deg=ys,
        position_std_m=(sx, sy, sz),
    )


# --- sensor_msgs -----------------------------------------------------------------------------------
_UNKNOWN_COV = (-1.0,) + (0.0,) * 8


def _diag_cov(std: Sequence[float] | NDArray[np.float64]) -> tuple[float, ...]:
    c = [0.0] * 9
    for i, s in enumerate(std):
        c[4 * i] = float(s) ** 2
    return tuple(c)


def ins_orientation_xyzw(sol: InsSolution) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of ``R_world_body`` (ENU <- FLU) for the solution's attitude."""
    m = attitude_to_matrix(sol.roll_deg, sol.pitch_deg, sol.yaw_deg)
    q = Rotation.from_matrix(m).as_quat()
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


def encode_imu_from_solution(sol: InsSolution, frame_id: str = BODY_FRAME) -> bytes:
    """``sensor_msgs/msg/Imu`` with the orientation only (rates and accelerations flagged unknown).

    A solution without attitude (NaN, e.g. from a position-only source) is written as REP 145
    says: orientation flagged unknown (``orientation_covariance[0] = -1``), identity quaternion.
    """
    if not np.isfinite((sol.roll_deg, sol.pitch_deg, sol.yaw_deg)).all():
        return encode_imu(
            sol.device_time_ns, (0.0, 0.0, 0.0, 1.0), orientation_covariance=_UNKNOWN_COV, frame_id=frame_id
        )
    stds = (sol.roll_std_deg, sol.pitch_std_deg, sol.yaw_std_deg)
    ocov = _diag_cov(np.deg2rad(stds)) if all(np.isfinite(stds)) else (0.0,) * 9
    return encode_imu(
        sol.device_time_ns,
        ins_orientation_xyzw(sol),
        orientation_covariance=ocov,
        frame_id=frame_id,
    )


def encode_imu(
    stamp_ns: int,
    orientation_xyzw: Sequence[float],
    *,
    orientation_covariance: Sequence[float] = (0.0,) * 9,
    angular_velocity: Sequence[float] = (0.0, 0.0, 0.0),
    angular_velocity_covariance: Sequence[float] = _UNKNOWN_COV,
    linear_acceleration: Sequence[float] = (0.0, 0.0, 0.0),
    linear_acceleration_covariance: Sequence[float] = _UNKNOWN_COV,
    frame_id: str = BODY_FRAME,
) -> bytes:
    """``sensor_msgs/msg/Imu`` from its fields (rates and accelerations default to unknown)."""
    out = CdrWriter()
    out.header(stamp_ns, frame_id)
    out.f64s(
        tuple(orientation_xyzw)
        + tuple(orientation_covariance)
        + tuple(angular_velocity)
        + tuple(angular_velocity_covariance)
        + tuple(linear_acceleration)
        + tuple(linear_acceleration_covariance)
    )
    return out.done()


def decode_imu(data: bytes) -> ImuMsg:
    """Inverse of :func:`encode_imu`."""
    r = CdrReader(data, SCHEMA_IMU)
    stamp_ns, frame_id = r.header()
    v = r.f64s(4 + 9 + 3 + 9 + 3 + 9, "imu body")
    return ImuMsg(
        stamp_ns,
        frame_id,
        (v[0], v[1], v[2], v[3]),
        v[4:13],
        (v[13], v[14], v[15]),
        v[16:25],
        (v[25], v[26], v[27]),
        v[28:37],
    )


def encode_navsatfix_from_solution(sol: InsSolution, frame_id: str = INS_FRAME) -> bytes:
    """``sensor_msgs/msg/NavSatFix``: position, diagonal covariance when the device gives std devs."""
    finite = bool(np.isfinite([sol.latitude_deg, sol.longitude_deg, sol.altitude_m]).all())
    known = bool(np.isfinite(sol.position_std_m).all())
    return encode_navsatfix(
        sol.device_time_ns,
        sol.latitude_deg,
        sol.longitude_deg,
        sol.altitude_m,
        status=NAVSAT_STATUS_FIX if finite else NAVSAT_STATUS_NO_FIX,
        position_covariance=_diag_cov(sol.position_std_m) if known else (0.0,) * 9,
        position_covariance_type=COVARIANCE_TYPE_DIAGONAL_KNOWN if known else COVARIANCE_TYPE_UNKNOWN,
        frame_id=frame_id,
    )


def encode_navsatfix(
    stamp_ns: int,
    latitude_deg: float,
    longitude_deg: float,
    altitude_m: float,
    *,
    status: int = NAVSAT_STATUS_FIX,
    service: int = NAVSAT_SERVICE_GPS,
    position_covariance: Sequence[float] = (0.0,) * 9,
    position_covariance_type: int = COVARIANCE_TYPE_UNKNOWN,
    frame_id: str = INS_FRAME,
) -> bytes:
    """``sensor_msgs/msg/NavSatFix`` from its fields."""
    out = CdrWriter()
    out.header(stamp_ns, frame_id)
    out.pack(I8, 1, status)
    out.pack(U16, 2, service)
    out.f64s((latitude_deg, longitude_deg, altitude_m, *position_covariance))
    out.u8(position_covariance_type)
    return out.done()


def decode_navsatfix(data: bytes) -> NavSatFixMsg:
    """Inverse of :func:`encode_navsatfix`."""
    r = CdrReader(data, SCHEMA_NAVSATFIX)
    stamp_ns, frame_id = r.header()
    (status,) = r.unpack(I8, 1, "status.status")
    (service,) = r.unpack(U16, 2, "status.service")
    v = r.f64s(12, "position")
    cov_type = r.u8("position_covariance_type")
    return NavSatFixMsg(stamp_ns, frame_id, status, service, v[0], v[1], v[2], v[3:12], cov_type)


# --- geometry_msgs/PoseStamped ---------------------------------------------------------------------
def encode_pose_stamped(
    stamp_ns: int,
    rotation: NDArray[np.float64],
    translation: Sequence[float] | NDArray[np.float64],
    frame_id: str = WORLD_FRAME,
) -> bytes:
    """Pose of base_link in ``frame_id``: ``rotation`` is ``R_frame_body`` (3, 3), ``translation`` (3,)."""
    q = Rotation.from_matrix(np.asarray(rotation, dtype=np.float64)).as_quat()
    t = np.asarray(translation, dtype=np.float64).reshape(3)
    out = CdrWriter()
    out.header(stamp_ns, frame_id)
    out.f64s((float(t[0]), float(t[1]), float(t[2]), float(q[0]), float(q[1]), float(q[2]), float(q[3])))
    return out.done()


def decode_pose_stamped(data: bytes) -> PoseMsg:
    """Inverse of :func:`encode_pose_stamped`."""
    r = CdrReader(data, SCHEMA_POSE_STAMPED)
    stamp_ns, frame_id = r.header()
    v = r.f64s(7, "pose")
    return PoseMsg(stamp_ns, frame_id, np.array(v[:3]), np.array(v[3:]))


# --- canopycorr_msgs/RecorderStats -----------------------------------------------------------------
def encode_recorder_stats(stats: RecorderStats, frame_id: str = "") -> bytes:
    """``canopycorr_msgs/msg/RecorderStats``: the once-a-second counters of a live recording."""
    out = CdrWriter()
    out.header(stats.stamp_ns, frame_id)
    out.pack(F64, 8, float(stats.uptime_s))
    for v in (stats.bytes_written, stats.rotations_written, stats.write_errors):
        out.pack(U64, 8, int(v))
    out.pack(U32, 4, len(stats.streams))
    for s in stats.streams:
        out.string(s.name)
        for v in (s.received, s.written, s.malformed, s.dropped, s.disconnects):
            out.pack(U64, 8, int(v))
        out.pack(F64, 8, float(s.rate_hz))
        out.u8(1 if s.offset_valid else 0)
        out.pack(F64, 8, float(s.clock_offset_s))
        out.pack(F64, 8, float(s.clock_offset_jitter_s))
    return out.done()


def decode_recorder_stats(data: bytes) -> RecorderStats:
    """Inverse of :func:`encode_recorder_stats`."""
    r = CdrReader(data, SCHEMA_RECORDER_STATS)
    stamp_ns, _ = r.header()
    (uptime,) = r.unpack(F64, 8, "uptime_s")
    (nbytes,) = r.unpack(U64, 8, "bytes_written")
    (rotations,) = r.unpack(U64, 8, "rotations_written")
    (errors,) = r.unpack(U64, 8, "write_errors")
    (n,) = r.unpack(U32, 4, "streams.length")
    streams = []
    for i in range(n):
        name = r.string(f"streams[{i}].name")
        counts = [r.unpack(U64, 8, f"streams[{i}] counters")[0] for _ in range(5)]
        (rate,) = r.unpack(F64, 8, f"streams[{i}].rate_hz")
        valid = bool(r.u8(f"streams[{i}].offset_valid"))
        (offset,) = r.unpack(F64, 8, f"streams[{i}].clock_offset_s")
        (jitter,) = r.unpack(F64, 8, f"streams[{i}].clock_offset_jitter_s")
        received, written, malformed, dropped, disconnects = counts
        streams.append(
            StreamStats(name, received, written, malformed, dropped, disconnects, rate, valid, offset, jitter)
        )
    return RecorderStats(stamp_ns, uptime, nbytes, rotations, errors, tuple(streams))


# --- canopycorr_msgs/RecorderStatus ----------------------------------------------------------------
def encode_recorder_status(status: RecorderStatus, frame_id: str = "") -> bytes:
    """``canopycorr_msgs/msg/RecorderStatus``: fix, satellites, INS status, PPS, speed, disk, warnings."""
    out = CdrWriter()
    out.header(status.stamp_ns, frame_id)
    out.string(status.fix)
    for v in (status.position_type, status.satellites, status.ins_status, status.pps_status):
        out.pack(I32, 4, int(v))
    out.pack(F64, 8, float(status.speed_mps))
    out.pack(I64, 8, int(status.disk_free_bytes))
    out.pack(F64, 8, float(status.disk_minutes_left))
    out.pack(U32, 4, len(status.warnings))
    for w in status.warnings:
        out.string(w)
    return out.done()


def decode_recorder_status(data: bytes) -> RecorderStatus:
    """Inverse of :func:`encode_recorder_status`."""
    r = CdrReader(data, SCHEMA_RECORDER_STATUS)
    stamp_ns, _ = r.header()
    fix = r.string("fix")
    ints = [r.unpack(I32, 4, name)[0] for name in ("position_type", "satellites", "ins_status", "pps_status")]
    (speed,) = r.unpack(F64, 8, "speed_mps")
    (free,) = r.unpack(I64, 8, "disk_free_bytes")
    (minutes,) = r.unpack(F64, 8, "disk_minutes_left")
    (n,) = r.unpack(U32, 4, "warnings.length")
    warnings = tuple(r.string(f"warnings[{i}]") for i in range(n))
    return RecorderStatus(stamp_ns, fix, ints[0], ints[1], ints[2], ints[3], speed, free, minutes, warnings)


DECODERS: dict[str, Callable[[bytes], Any]] = {
    SCHEMA_VELODYNE_SCAN: decode_velodyne_scan,
    SCHEMA_RAW_PACKET: decode_raw_packet,
    SCHEMA_INS_SOLUTION: decode_ins_solution,
    SCHEMA_IMU: decode_imu,
    SCHEMA_NAVSATFIX: decode_navsatfix,
    SCHEMA_POSE_STAMPED: decode_pose_stamped,
    SCHEMA_RECORDER_STATS: decode_recorder_stats,
    SCHEMA_RECORDER_STATUS: decode_recorder_status,
    SCHEMA_PRESCRIPTION: decode_prescription,
}
"""Decoder per schema name; replay and info decode through this table."""
