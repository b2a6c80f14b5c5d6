"""The canopycorr drive log format: topics, ROS 2 message definitions, CDR codecs, metadata keys.

Every channel is a ROS 2 message (schema encoding ``ros2msg``, message encoding ``cdr``) so that
rosbags, Foxglove, Rerun's MCAP importer and ROS 2 tools read a drive without help. The encoders
here are hand-packed for speed; their bytes are identical to those of the generic ROS 2 CDR
serializer (little-endian CDR, alignment counted from the end of the 4-byte encapsulation header).

Stamps: MCAP ``log_time`` is the host receive time on the recorder clock; ``publish_time`` and
header stamps are device time mapped to UTC (see ``docs/log-format.md``).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from canopycorr.frames import BODY_FRAME, INS_FRAME, LIDAR_FRAME, WORLD_FRAME, attitude_to_matrix
from recorder.cdr import NS_PER_S, STAMP, U32, CdrReader, CdrWriter, LogFormatError
from recorder.records import InsSolution

LOG_FORMAT_VERSION = "1.0"
"""Version of this format; bumped on any change to topics, message definitions or metadata keys."""

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"

# --- topics ---------------------------------------------------------------------------------------
TOPIC_VELODYNE_PACKETS = "/velodyne_packets"
TOPIC_VELODYNE_POSITION = "/velodyne_position"
TOPIC_INS_RAW = "/ins/raw"
TOPIC_INS_SOLUTION = "/ins/solution"
TOPIC_INS_IMU = "/ins/imu"
TOPIC_INS_FIX = "/ins/fix"
TOPIC_RECORDER_STATS = "/recorder/stats"
TOPIC_RECORDER_MALFORMED = "/recorder/malformed"
TOPIC_TRUTH_POSE = "/truth/pose"

# --- schema names ---------------------------------------------------------------------------------
SCHEMA_VELODYNE_SCAN = "velodyne_msgs/msg/VelodyneScan"
SCHEMA_VELODYNE_PACKET = "velodyne_msgs/msg/VelodynePacket"
SCHEMA_IMU = "sensor_msgs/msg/Imu"
SCHEMA_NAVSATFIX = "sensor_msgs/msg/NavSatFix"
SCHEMA_POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
SCHEMA_RAW_PACKET = "canopycorr_msgs/msg/RawPacket"
SCHEMA_INS_SOLUTION = "canopycorr_msgs/msg/InsSolution"
SCHEMA_RECORDER_STATS = "canopycorr_msgs/msg/RecorderStats"

# --- raw stream / protocol names (RawPacket.protocol) ------------------------------------------------
PROTOCOL_VLP16_POSITION = "vlp16_position"
PROTOCOL_VLP16_DATA = "vlp16_data"
PROTOCOL_INERTIALLABS = "inertiallabs"
PROTOCOL_NMEA = "nmea"
INS_PROTOCOLS = (PROTOCOL_INERTIALLABS, PROTOCOL_NMEA)

# --- VLP-16 packet geometry -----------------------------------------------------------------------
VLP16_DATA_SIZE = 1206
VLP16_POSITION_SIZE = 512
VLP16_BLOCK_FLAG = b"\xff\xee"
VLP16_DATA_TOH_OFFSET = 1200
VLP16_POSITION_TOH_OFFSET = 198

# --- metadata record names and keys ---------------------------------------------------------------
METADATA_RECORDING = "canopycorr.recording"
"""Keys: log_format_version, software_version, source, site, created_utc, config (JSON)."""
METADATA_LIDAR = "canopycorr.lidar"
"""Keys: model, frame_id, return_mode, model_source, product_id (imports), rpm (when known)."""
METADATA_INS = "canopycorr.ins"
"""Keys: protocol, frame_id, attitude_convention."""
METADATA_MOUNT = "canopycorr.mount"
"""Keys: base_link_T_velodyne (JSON 4x4 row-major), nozzle_distances_m (JSON list)."""
METADATA_SIMULATION = "canopycorr.simulation"
METADATA_TRUTH = "canopycorr.truth"
METADATA_CLOSE = "canopycorr.close"
"""Written by ``DriveWriter.close``: counts per topic, clock offsets, write errors (JSON values)."""
METADATA_REPAIR = "canopycorr.repair"
"""Written by ``recorder.reading.repair_drive``: the source file and where its read stopped."""

KEY_LOG_FORMAT_VERSION = "log_format_version"
KEY_SOFTWARE_VERSION = "software_version"
KEY_SOURCE = "source"
KEY_SITE = "site"
KEY_CREATED_UTC = "created_utc"
KEY_CONFIG = "config"
KEY_MODEL = "model"
KEY_FRAME_ID = "frame_id"
KEY_RETURN_MODE = "return_mode"
KEY_RPM = "rpm"
KEY_PROTOCOL = "protocol"
KEY_ATTITUDE_CONVENTION = "attitude_convention"
KEY_BASE_LINK_T_VELODYNE = "base_link_T_velodyne"
KEY_NOZZLE_DISTANCES_M = "nozzle_distances_m"
KEY_MESSAGE_COUNTS = "message_counts"
KEY_CLOCK_OFFSETS = "clock_offsets"
KEY_WRITE_ERRORS = "write_errors"
KEY_LAST_ERROR = "last_error"
KEY_MODEL_SOURCE = "model_source"
KEY_PRODUCT_ID = "product_id"
KEY_REPAIR_SOURCE = "source"
KEY_REPAIR_STOPPED = "stopped"

ATTITUDE_CONVENTION = (
    "yaw deg clockwise from true north 0..360, pitch deg positive nose up, roll deg positive right "
    "side down; R_world_body = Rz(90-yaw) Ry(-pitch) Rx(roll), world ENU, body FLU"
)

# --- message definitions (ROS 2 concatenated msgdef) ----------------------------------------------
_SEP = "=" * 80 + "\n"
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_QUATERNION = "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
_VECTOR3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
_POINT = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
_VPACKET_BODY = "builtin_interfaces/Time stamp\nuint8[1206] data\n"

MSGDEF_VELODYNE_PACKET = _VPACKET_BODY + _SEP + _TIME
MSGDEF_VELODYNE_SCAN = (
    "std_msgs/Header header\nVelodynePacket[] packets\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
    + _SEP
    + "MSG: velodyne_msgs/VelodynePacket\n"
    + _VPACKET_BODY
)
MSGDEF_IMU = (
    "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n"
    "geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n"
    "geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
    + _SEP
    + _QUATERNION
    + _SEP
    + _VECTOR3
)
MSGDEF_NAVSATFIX = (
    "uint8 COVARIANCE_TYPE_UNKNOWN=0\nuint8 COVARIANCE_TYPE_APPROXIMATED=1\n"
    "uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN=2\nuint8 COVARIANCE_TYPE_KNOWN=3\n"
    "std_msgs/Header header\nsensor_msgs/NavSatStatus status\nfloat64 latitude\nfloat64 longitude\n"
    "float64 altitude\nfloat64[9] position_covariance\nuint8 position_covariance_type\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
    + _SEP
    + "MSG: sensor_msgs/NavSatStatus\n"
    "int8 STATUS_NO_FIX=-1\nint8 STATUS_FIX=0\nint8 STATUS_SBAS_FIX=1\nint8 STATUS_GBAS_FIX=2\n"
    "uint16 SERVICE_GPS=1\nuint16 SERVICE_GLONASS=2\nuint16 SERVICE_COMPASS=4\nuint16 SERVICE_GALILEO=8\n"
    "int8 status\nuint16 service\n"
)
MSGDEF_POSE_STAMPED = (
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
    + _SEP
    + "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
    + _SEP
    + _POINT
    + _SEP
    + _QUATERNION
)
MSGDEF_RAW_PACKET = (
    "std_msgs/Header header\nbuiltin_interfaces/Time receive_stamp\nstring protocol\nuint8[] data\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
)
MSGDEF_INS_SOLUTION = (
    "std_msgs/Header header\nint64 device_time_ns\nint64 gps_ms_of_week\nfloat64 roll_deg\n"
    "float64 pitch_deg\nfloat64 yaw_deg\nfloat64 latitude_deg\nfloat64 longitude_deg\nfloat64 altitude_m\n"
    "float64[3] velocity_enu_mps\nint32 status\nfloat64 roll_std_deg\nfloat64 pitch_std_deg\n"
    "float64 yaw_std_deg\nfloat64[3] position_std_m\n" + _SEP + _HEADER + _SEP + _TIME
)
MSGDEF_RECORDER_STATS = (
    "std_msgs/Header header\nfloat64 uptime_s\nuint64 bytes_written\nuint64 rotations_written\n"
    "uint64 write_errors\nStreamStats[] streams\n"
    + _SEP
    + _HEADER
    + _SEP
    + _TIME
    + _SEP
    + "MSG: canopycorr_msgs/StreamStats\n"
    "string name\nuint64 received\nuint64 written\nuint64 malformed\nuint64 dropped\nuint64 disconnects\n"
    "float64 rate_hz\n"
    "bool offset_valid\nfloat64 clock_offset_s\nfloat64 clock_offset_jitter_s\n"
)

MSGDEFS: dict[str, str] = {
    SCHEMA_VELODYNE_SCAN: MSGDEF_VELODYNE_SCAN,
    SCHEMA_VELODYNE_PACKET: MSGDEF_VELODYNE_PACKET,
    SCHEMA_IMU: MSGDEF_IMU,
    SCHEMA_NAVSATFIX: MSGDEF_NAVSATFIX,
    SCHEMA_POSE_STAMPED: MSGDEF_POSE_STAMPED,
    SCHEMA_RAW_PACKET: MSGDEF_RAW_PACKET,
    SCHEMA_INS_SOLUTION: MSGDEF_INS_SOLUTION,
    SCHEMA_RECORDER_STATS: MSGDEF_RECORDER_STATS,
}

TOPIC_SCHEMAS: dict[str, str] = {
    TOPIC_VELODYNE_PACKETS: SCHEMA_VELODYNE_SCAN,
    TOPIC_VELODYNE_POSITION: SCHEMA_RAW_PACKET,
    TOPIC_INS_RAW: SCHEMA_RAW_PACKET,
    TOPIC_INS_SOLUTION: SCHEMA_INS_SOLUTION,
    TOPIC_INS_IMU: SCHEMA_IMU,
    TOPIC_INS_FIX: SCHEMA_NAVSATFIX,
    TOPIC_RECORDER_STATS: SCHEMA_RECORDER_STATS,
    TOPIC_RECORDER_MALFORMED: SCHEMA_RAW_PACKET,
    TOPIC_TRUTH_POSE: SCHEMA_POSE_STAMPED,
}
"""The schema each topic of the format carries."""

NAVSAT_STATUS_NO_FIX = -1
NAVSAT_STATUS_FIX = 0
NAVSAT_SERVICE_GPS = 1
COVARIANCE_TYPE_UNKNOWN = 0
COVARIANCE_TYPE_DIAGONAL_KNOWN = 2


# --- records for decoded messages ------------------------------------------------------------------
IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class VelodyneScanMsg:
    """One rotation: header stamp (device time of the first packet, UTC ns), per-packet receive stamps."""

    stamp_ns: int
    frame_id: str
    packet_stamps_ns: IntArray
    packets: list[bytes]


@dataclass(frozen=True)
class RawPacketMsg:
    """A raw packet or byte chunk as received (position packet, INS frame or NMEA sentence)."""

    stamp_ns: int
    frame_id: str
    receive_ns: int
    protocol: str
    data: bytes


@dataclass(frozen=True)
class ImuMsg:
    """A decoded ``sensor_msgs/msg/Imu``."""

    stamp_ns: int
    frame_id: str
    orientation_xyzw: tuple[float, float, float, float]
    orientation_covariance: tuple[float, ...]
    angular_velocity: tuple[float, float, float]
    angular_velocity_covariance: tuple[float, ...]
    linear_acceleration: tuple[float, float, float]
    linear_acceleration_covariance: tuple[float, ...]


@dataclass(frozen=True)
class NavSatFixMsg:
    """A decoded ``sensor_msgs/msg/NavSatFix``."""

    stamp_ns: int
    frame_id: str
    status: int
    service: int
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    position_covariance: tuple[float, ...]
    position_covariance_type: int


@dataclass(frozen=True)
class PoseMsg:
    """``geometry_msgs/PoseStamped``: the pose of base_link in ``frame_id`` (``R_frame_body``, position)."""

    stamp_ns: int
    frame_id: str
    translation: FloatArray
    quaternion_xyzw: FloatArray

    @property
    def rotation(self) -> FloatArray:
        return np.asarray(Rotation.from_quat(self.quaternion_xyzw).as_matrix(), dtype=np.float64)


@dataclass(frozen=True)
class StreamStats:
    """Counters of one input stream, as written once a second to ``/recorder/stats``."""

    name: str
    received: int = 0
    written: int = 0
    malformed: int = 0
    dropped: int = 0
    disconnects: int = 0
    rate_hz: float = 0.0
    offset_valid: bool = False
    clock_offset_s: float = 0.0
    clock_offset_jitter_s: float = 0.0


@dataclass(frozen=True)
class RecorderStats:
    """One ``/recorder/stats`` message."""

    stamp_ns: int
    uptime_s: float
    bytes_written: int
    rotations_written: int
    write_errors: int
    streams: tuple[StreamStats, ...] = field(default_factory=tuple)

    def stream(self, name: str) -> StreamStats:
        for s in self.streams:
            if s.name == name:
                return s
        raise KeyError(f"no stream {name!r} in recorder stats (have {[s.name for s in self.streams]})")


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
    pos = r.pos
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
_I64 = struct.Struct("<q")
_I32 = struct.Struct("<i")


def encode_ins_solution(sol: InsSolution, frame_id: str = INS_FRAME) -> bytes:
    """``canopycorr_msgs/msg/InsSolution`` of a decoded INS solution."""
    out = CdrWriter()
    out.header(sol.device_time_ns, frame_id)
    out.pack(_I64, 8, int(sol.device_time_ns))
    out.pack(_I64, 8, int(sol.gps_ms_of_week))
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
    out.pack(_I32, 4, int(sol.status))
    out.f64s((sol.roll_std_deg, sol.pitch_std_deg, sol.yaw_std_deg, *sol.position_std_m))
    return out.done()


def decode_ins_solution(data: bytes) -> InsSolution:
    """Inverse of :func:`encode_ins_solution`."""
    r = CdrReader(data, SCHEMA_INS_SOLUTION)
    r.header()
    (device_ns,) = r.unpack(_I64, 8, "device_time_ns")
    (ms_of_week,) = r.unpack(_I64, 8, "gps_ms_of_week")
    roll, pitch, yaw, lat, lon, alt, ve, vn, vu = r.f64s(9, "attitude/position/velocity")
    (status,) = r.unpack(_I32, 4, "status")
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


_I8 = struct.Struct("<b")
_U16 = struct.Struct("<H")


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
    out.pack(_I8, 1, status)
    out.pack(_U16, 2, service)
    out.f64s((latitude_deg, longitude_deg, altitude_m, *position_covariance))
    out.buf.append(position_covariance_type & 0xFF)
    return out.done()


def decode_navsatfix(data: bytes) -> NavSatFixMsg:
    """Inverse of :func:`encode_navsatfix`."""
    r = CdrReader(data, SCHEMA_NAVSATFIX)
    stamp_ns, frame_id = r.header()
    (status,) = r.unpack(_I8, 1, "status.status")
    (service,) = r.unpack(_U16, 2, "status.service")
    v = r.f64s(12, "position")
    r._need(1, "position_covariance_type")
    cov_type = r.data[r.pos]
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
_U64 = struct.Struct("<Q")
_F64 = struct.Struct("<d")


def encode_recorder_stats(stats: RecorderStats, frame_id: str = "") -> bytes:
    """``canopycorr_msgs/msg/RecorderStats``: the once-a-second counters of a live recording."""
    out = CdrWriter()
    out.header(stats.stamp_ns, frame_id)
    out.pack(_F64, 8, float(stats.uptime_s))
    for v in (stats.bytes_written, stats.rotations_written, stats.write_errors):
        out.pack(_U64, 8, int(v))
    out.pack(U32, 4, len(stats.streams))
    for s in stats.streams:
        out.string(s.name)
        for v in (s.received, s.written, s.malformed, s.dropped, s.disconnects):
            out.pack(_U64, 8, int(v))
        out.pack(_F64, 8, float(s.rate_hz))
        out.buf.append(1 if s.offset_valid else 0)
        out.pack(_F64, 8, float(s.clock_offset_s))
        out.pack(_F64, 8, float(s.clock_offset_jitter_s))
    return out.done()


def decode_recorder_stats(data: bytes) -> RecorderStats:
    """Inverse of :func:`encode_recorder_stats`."""
    r = CdrReader(data, SCHEMA_RECORDER_STATS)
    stamp_ns, _ = r.header()
    (uptime,) = r.unpack(_F64, 8, "uptime_s")
    (nbytes,) = r.unpack(_U64, 8, "bytes_written")
    (rotations,) = r.unpack(_U64, 8, "rotations_written")
    (errors,) = r.unpack(_U64, 8, "write_errors")
    (n,) = r.unpack(U32, 4, "streams.length")
    streams = []
    for i in range(n):
        name = r.string(f"streams[{i}].name")
        counts = [r.unpack(_U64, 8, f"streams[{i}] counters")[0] for _ in range(5)]
        (rate,) = r.unpack(_F64, 8, f"streams[{i}].rate_hz")
        r._need(1, f"streams[{i}].offset_valid")
        valid = bool(r.data[r.pos])
        r.pos += 1
        (offset,) = r.unpack(_F64, 8, f"streams[{i}].clock_offset_s")
        (jitter,) = r.unpack(_F64, 8, f"streams[{i}].clock_offset_jitter_s")
        received, written, malformed, dropped, disconnects = counts
        streams.append(
            StreamStats(name, received, written, malformed, dropped, disconnects, rate, valid, offset, jitter)
        )
    return RecorderStats(stamp_ns, uptime, nbytes, rotations, errors, tuple(streams))


DECODERS: dict[str, Callable[[bytes], Any]] = {
    SCHEMA_VELODYNE_SCAN: decode_velodyne_scan,
    SCHEMA_RAW_PACKET: decode_raw_packet,
    SCHEMA_INS_SOLUTION: decode_ins_solution,
    SCHEMA_IMU: decode_imu,
    SCHEMA_NAVSATFIX: decode_navsatfix,
    SCHEMA_POSE_STAMPED: decode_pose_stamped,
    SCHEMA_RECORDER_STATS: decode_recorder_stats,
}
"""Decoder per schema name; replay and info decode through this table."""


# --- VLP-16 packet fields ---------------------------------------------------------------------------
def vlp16_top_of_hour_us(packet: bytes) -> int:
    """The packet's timestamp: microseconds since the top of the hour (offset 1200, uint32 LE)."""
    return int(U32.unpack_from(packet, VLP16_DATA_TOH_OFFSET)[0])


def vlp16_position_top_of_hour_us(packet: bytes) -> int:
    """A position packet's timestamp: microseconds since the top of the hour (offset 198, uint32 LE)."""
    return int(U32.unpack_from(packet, VLP16_POSITION_TOH_OFFSET)[0])


def vlp16_first_azimuth(packet: bytes) -> int:
    """Azimuth of block 0 in 0.01 degree (offset 2, uint16 LE)."""
    return packet[2] | (packet[3] << 8)


def check_vlp16_data_packet(packet: bytes) -> str | None:
    """Why ``packet`` is not a VLP-16 data packet (size, block flags), or None if it is.

    Azimuths are not checked: real sensors write 36000 now and then (a wrap inside a packet).
    """
    if len(packet) != VLP16_DATA_SIZE:
        return f"size {len(packet)} bytes, expected {VLP16_DATA_SIZE}"
    for b in range(12):
        o = 100 * b
        if packet[o : o + 2] != VLP16_BLOCK_FLAG:
            return f"block {b}: flag {packet[o : o + 2].hex()} at offset {o}, expected ffee"
    return None


def check_vlp16_position_packet(packet: bytes) -> str | None:
    """Why ``packet`` is not a VLP-16 position packet (size, fields, NMEA sentence and checksum:
    :func:`recorder.protocols.position.position_packet_problem`), or None if it is."""
    if len(packet) != VLP16_POSITION_SIZE:
        return f"size {len(packet)} bytes, expected {VLP16_POSITION_SIZE}"
    from recorder.protocols.position import position_packet_problem

    return position_packet_problem(packet)


# --- batch decoding (many messages of one topic at once) --------------------------------------------
# The per-message decoders above cost a few microseconds a message in Python; a drive holds hundreds
# of thousands of truth poses and INS solutions. The batch decoders read equal-length payloads as
# rows of one (N, L) byte array. The field offsets come from walking the group's first message with
# CdrReader exactly as the per-message decoder does, and are checked against that decoder's own
# result for the first message. A row whose layout-determining bytes (encapsulation header,
# frame_id length and text) differ from the first one's goes through the per-message decoder, so a
# malformed message raises that decoder's LogFormatError.
U8Array = NDArray[np.uint8]


class BatchDecodeError(LogFormatError):
    """A message of a batch that does not decode: ``index`` is its position in the batch."""

    def __init__(self, index: int, error: LogFormatError) -> None:
        super().__init__(f"message {index} of the batch: {error}")
        self.index = index
        self.error = error


@dataclass(frozen=True, eq=False)
class PoseArrays:
    """Many ``geometry_msgs/PoseStamped`` as arrays: header stamps (ns), positions, quaternions xyzw."""

    stamp_ns: IntArray
    translation: FloatArray
    quaternion_xyzw: FloatArray

    def __len__(self) -> int:
        return int(self.stamp_ns.size)


@dataclass(frozen=True, eq=False)
class InsSolutionArrays:
    """Many ``canopycorr_msgs/InsSolution`` as arrays, one row per message.

    ``values`` holds (roll, pitch, yaw, latitude, longitude, altitude) in degrees and metres,
    ``std`` (roll, pitch, yaw std in degrees, then the position std in metres).
    """

    stamp_ns: IntArray
    device_time_ns: IntArray
    gps_ms_of_week: IntArray
    values: FloatArray
    velocity_enu_mps: FloatArray
    status: NDArray[np.int32]
    std: FloatArray

    def __len__(self) -> int:
        return int(self.stamp_ns.size)


def _stamps_ns(sec: NDArray[np.int32], nsec: NDArray[np.uint32]) -> IntArray:
    return sec.astype(np.int64) * NS_PER_S + nsec.astype(np.int64)


def _same_bits(a: Sequence[float] | FloatArray, b: Sequence[float] | FloatArray) -> bool:
    return bool(
        np.array_equal(
            np.asarray(a, dtype=np.float64).view(np.uint64), np.asarray(b, dtype=np.float64).view(np.uint64)
        )
    )


@dataclass(frozen=True)
class _RowCodec:
    """How one message type is read in bulk: its layout probe, vector reader and row decoder."""

    schema: str
    layout: Callable[[bytes], tuple[int, np.dtype]]  # (end of the layout-determining prefix, row dtype)
    columns: Callable[[NDArray[np.void]], dict[str, np.ndarray]]
    scalar: Callable[[bytes], dict[str, np.ndarray]]
    shapes: dict[str, tuple[tuple[int, ...], type]]  # per column: shape of one row, dtype


def _pose_layout(first: bytes) -> tuple[int, np.dtype]:
    r = CdrReader(first, SCHEMA_POSE_STAMPED)
    r.align(4)
    stamp = r.pos
    r.header()
    prefix_end = r.pos
    r.align(8)
    pose = r.pos
    r.f64s(7, "pose")
    dtype = np.dtype(
        {
            "names": ["sec", "nsec", "pose"],
            "formats": ["<i4", "<u4", ("<f8", (7,))],
            "offsets": [stamp, stamp + 4, pose],
            "itemsize": len(first),
        }
    )
    return prefix_end, dtype


def _pose_columns(rec: NDArray[np.void]) -> dict[str, np.ndarray]:
    pose = rec["pose"].astype(np.float64)
    return {
        "stamp_ns": _stamps_ns(rec["sec"], rec["nsec"]),
        "translation": pose[:, :3],
        "quaternion_xyzw": pose[:, 3:],
    }


def _pose_scalar(data: bytes) -> dict[str, np.ndarray]:
    msg = decode_pose_stamped(data)
    return {
        "stamp_ns": np.array([msg.stamp_ns], dtype=np.int64),
        "translation": np.asarray(msg.translation, dtype=np.float64).reshape(1, 3),
        "quaternion_xyzw": np.asarray(msg.quaternion_xyzw, dtype=np.float64).reshape(1, 4),
    }


def _ins_layout(first: bytes) -> tuple[int, np.dtype]:
    r = CdrReader(first, SCHEMA_INS_SOLUTION)
    r.align(4)
    stamp = r.pos
    r.header()
    prefix_end = r.pos
    offsets = []
    for fmt, align, name in ((_I64, 8, "device_time_ns"), (_I64, 8, "gps_ms_of_week")):
        r.align(align)
        offsets.append(r.pos)
        r.unpack(fmt, align, name)
    r.align(8)
    offsets.append(r.pos)
    r.f64s(9, "attitude/position/velocity")
    r.align(4)
    offsets.append(r.pos)
    r.unpack(_I32, 4, "status")
    r.align(8)
    offsets.append(r.pos)
    r.f64s(6, "standard deviations")
    dtype = np.dtype(
        {
            "names": ["sec", "nsec", "device", "ms", "vals", "status", "std"],
            "formats": ["<i4", "<u4", "<i8", "<i8", ("<f8", (9,)), "<i4", ("<f8", (6,))],
            "offsets": [stamp, stamp + 4, *offsets],
            "itemsize": len(first),
        }
    )
    return prefix_end, dtype


def _ins_columns(rec: NDArray[np.void]) -> dict[str, np.ndarray]:
    vals = rec["vals"].astype(np.float64)
    return {
        "stamp_ns": _stamps_ns(rec["sec"], rec["nsec"]),
        "device_time_ns": rec["device"].astype(np.int64),
        "gps_ms_of_week": rec["ms"].astype(np.int64),
        "values": vals[:, :6],
        "velocity_enu_mps": vals[:, 6:],
        "status": rec["status"].astype(np.int32),
        "std": rec["std"].astype(np.float64),
    }


def _ins_scalar(data: bytes) -> dict[str, np.ndarray]:
    s = decode_ins_solution(data)
    r = CdrReader(data, SCHEMA_INS_SOLUTION)  # the header stamp, which InsSolution does not keep
    stamp_ns, _ = r.header()
    return {
        "stamp_ns": np.array([stamp_ns], dtype=np.int64),
        "device_time_ns": np.array([s.device_time_ns], dtype=np.int64),
        "gps_ms_of_week": np.array([s.gps_ms_of_week], dtype=np.int64),
        "values": np.array(
            [[s.roll_deg, s.pitch_deg, s.yaw_deg, s.latitude_deg, s.longitude_deg, s.altitude_m]],
            dtype=np.float64,
        ),
        "velocity_enu_mps": np.array([s.velocity_enu_mps], dtype=np.float64),
        "status": np.array([s.status], dtype=np.int32),
        "std": np.array(
            [(s.roll_std_deg, s.pitch_std_deg, s.yaw_std_deg, *s.position_std_m)], dtype=np.float64
        ),
    }


_POSE_CODEC = _RowCodec(
    SCHEMA_POSE_STAMPED,
    _pose_layout,
    _pose_columns,
    _pose_scalar,
    {"stamp_ns": ((), np.int64), "translation": ((3,), np.float64), "quaternion_xyzw": ((4,), np.float64)},
)
_INS_CODEC = _RowCodec(
    SCHEMA_INS_SOLUTION,
    _ins_layout,
    _ins_columns,
    _ins_scalar,
    {
        "stamp_ns": ((), np.int64),
        "device_time_ns": ((), np.int64),
        "gps_ms_of_week": ((), np.int64),
        "values": ((6,), np.float64),
        "velocity_enu_mps": ((3,), np.float64),
        "status": ((), np.int32),
        "std": ((6,), np.float64),
    },
)


def _columns_equal(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    for key, va in a.items():
        vb = b[key]
        if va.dtype.kind == "f":
            if not _same_bits(va, vb):
                return False
        elif not np.array_equal(va, vb):
            return False
    return True


def _decode_rows(codec: _RowCodec, rows: U8Array) -> dict[str, np.ndarray]:
    """Columns of the equal-length payloads ``rows`` (N, L); raises BatchDecodeError for the first bad row."""
    rows = np.ascontiguousarray(rows, dtype=np.uint8)
    if rows.ndim != 2:
        raise ValueError(f"payload rows must be a 2-D uint8 array, got shape {rows.shape}")
    n = rows.shape[0]
    if n == 0:
        return {k: np.zeros((0, *shape), dtype=dt) for k, (shape, dt) in codec.shapes.items()}
    first = rows[0].tobytes()
    try:
        prefix_end, dtype = codec.layout(first)
    except LogFormatError:
        ok = np.zeros(n, dtype=bool)  # no layout to share: every row on its own
    else:
        const = np.r_[0:4, 12:prefix_end] if prefix_end > 12 else np.arange(4)
        ok = (rows[:, const] == rows[0, const]).all(axis=1)
    out: dict[str, np.ndarray] | None = None
    if ok.any():
        vec = codec.columns(rows[ok].view(dtype)[:, 0])
        if _columns_equal({k: v[:1] for k, v in vec.items()}, codec.scalar(first)):
            out = {k: np.empty((n, *v.shape[1:]), dtype=v.dtype) for k, v in vec.items()}
            for k, v in vec.items():
                out[k][ok] = v
        else:  # the probe and the decoder disagree: trust the decoder for every row
            ok[:] = False
    for i in np.flatnonzero(~ok).tolist():
        try:
            one = codec.scalar(rows[i].tobytes())
        except BatchDecodeError:
            raise
        except LogFormatError as exc:
            raise BatchDecodeError(i, exc) from exc
        if out is None:
            out = {k: np.empty((n, *v.shape[1:]), dtype=v.dtype) for k, v in one.items()}
        for k, v in one.items():
            out[k][i] = v[0]
    assert out is not None
    return out


def _decode_batch(codec: _RowCodec, payloads: Sequence[bytes]) -> dict[str, np.ndarray]:
    """Columns of payloads of any lengths, in input order: grouped by length, each group as rows."""
    groups: dict[int, list[int]] = {}
    for i, p in enumerate(payloads):
        groups.setdefault(len(p), []).append(i)
    n = len(payloads)
    out: dict[str, np.ndarray] = {
        k: np.zeros((n, *shape), dtype=dt) for k, (shape, dt) in codec.shapes.items()
    }
    failures: list[BatchDecodeError] = []
    for length, idx in groups.items():
        rows = np.frombuffer(b"".join(payloads[i] for i in idx), dtype=np.uint8).reshape(len(idx), length)
        try:
            cols = _decode_rows(codec, rows)
        except BatchDecodeError as exc:
            failures.append(BatchDecodeError(idx[exc.index], exc.error))
            continue
        positions = np.asarray(idx, dtype=np.intp)
        for k, v in cols.items():
            out[k][positions] = v
    if failures:
        raise min(failures, key=lambda e: e.index)  # the first bad message, as one by one would
    return out


def decode_pose_stamped_rows(rows: U8Array) -> PoseArrays:
    """Equal-length ``PoseStamped`` payloads as rows of an (N, L) uint8 array, decoded at once.

    Bit-identical to :func:`decode_pose_stamped` row by row; a bad row raises
    :class:`BatchDecodeError` (its index and the per-message decoder's error).
    """
    c = _decode_rows(_POSE_CODEC, rows)
    return PoseArrays(c["stamp_ns"], c["translation"], c["quaternion_xyzw"])


def decode_pose_stamped_batch(payloads: Sequence[bytes]) -> PoseArrays:
    """Many ``PoseStamped`` payloads (any lengths and frame ids) decoded at once, in input order."""
    c = _decode_batch(_POSE_CODEC, payloads)
    return PoseArrays(c["stamp_ns"], c["translation"], c["quaternion_xyzw"])


def _ins_arrays(c: dict[str, np.ndarray]) -> InsSolutionArrays:
    return InsSolutionArrays(
        c["stamp_ns"],
        c["device_time_ns"],
        c["gps_ms_of_week"],
        c["values"],
        c["velocity_enu_mps"],
        c["status"],
        c["std"],
    )


def decode_ins_solution_rows(rows: U8Array) -> InsSolutionArrays:
    """Equal-length ``InsSolution`` payloads as rows of an (N, L) uint8 array, decoded at once.

    Bit-identical to :func:`decode_ins_solution` row by row; a bad row raises
    :class:`BatchDecodeError`.
    """
    return _ins_arrays(_decode_rows(_INS_CODEC, rows))


def decode_ins_solution_batch(payloads: Sequence[bytes]) -> InsSolutionArrays:
    """Many ``InsSolution`` payloads (any lengths and frame ids) decoded at once, in input order."""
    return _ins_arrays(_decode_batch(_INS_CODEC, payloads))
