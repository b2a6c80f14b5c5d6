"""Records of decoded log messages: frozen dataclasses, one per message type the format carries."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

NAVSAT_STATUS_NO_FIX = -1
NAVSAT_STATUS_FIX = 0
NAVSAT_SERVICE_GPS = 1
COVARIANCE_TYPE_UNKNOWN = 0
COVARIANCE_TYPE_DIAGONAL_KNOWN = 2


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


@dataclass(frozen=True)
class RecorderStatus:
    """One ``/recorder/status`` message: the field state of a live recording, once a second.

    Unknown values: ``fix`` ``unknown``, integers -1, floats NaN (the device did not say, or the
    protocol carries no such field).
    """

    stamp_ns: int
    fix: str = "unknown"
    position_type: int = -1
    satellites: int = -1
    ins_status: int = -1
    pps_status: int = -1
    speed_mps: float = float("nan")
    disk_free_bytes: int = -1
    disk_minutes_left: float = float("nan")
    warnings: tuple[str, ...] = ()
