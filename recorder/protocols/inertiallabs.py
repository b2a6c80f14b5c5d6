"""Inertial Labs INS binary protocol: framing and the OPVT (0x52) output format.

Frame (little-endian; docs/sensors.md section 3)::

    0  AA 55        header
    2  type         0x00 command (host -> INS), 0x01 data (INS -> host)
    3  id           output format code, 0x52 = OPVT
    4  uint16       length = total frame length - 2 (= payload + 6)
    6  payload
    .. uint16       checksum = 16-bit sum of every byte from offset 2 to the end of the payload

The OPVT payload is 92 bytes, the data blocks 07 20 22 24 53 50 52 10 12 30 32 01 36 3B F0 25 41 in
that order; see :data:`OPVT_FIELDS` for each field's type and scale. Altitudes are carried as the
height the solution gives (the toolkit uses the WGS-84 ellipsoidal height throughout).

:class:`FrameParser` takes arbitrary byte chunks (serial reads, UDP datagrams), resynchronises on
the header after garbage, checks length and checksum, and yields each OPVT frame with its decoded
:class:`InsSolution`; everything it drops is counted in :class:`FrameStats`.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

from recorder.clock import resolve_ms_of_week, utc_ns_to_gps_time
from recorder.protocols import ProtocolError
from recorder.records import InsSolution

HEADER = b"\xaa\x55"
TYPE_COMMAND = 0x00
TYPE_DATA = 0x01
ID_OPVT = 0x52
OPVT_PAYLOAD_SIZE = 92
OPVT_FRAME_SIZE = OPVT_PAYLOAD_SIZE + 8
MAX_FRAME_LENGTH = 2048
OPVT_BLOCKS = (
    0x07,
    0x20,
    0x22,
    0x24,
    0x53,
    0x50,
    0x52,
    0x10,
    0x12,
    0x30,
    0x32,
    0x01,
    0x36,
    0x3B,
    0xF0,
    0x25,
    0x41,
)
KG = 10.0  # gyro LSB per deg/s
KA = 4000.0  # accelerometer LSB per g

# (name, struct code, scale: raw = value * scale), in payload order.
OPVT_FIELDS: tuple[tuple[str, str, float], ...] = (
    ("heading_deg", "H", 100.0),  # 0x07
    ("pitch_deg", "h", 100.0),
    ("roll_deg", "h", 100.0),
    ("gyro_x_dps", "h", KG),  # 0x20
    ("gyro_y_dps", "h", KG),
    ("gyro_z_dps", "h", KG),
    ("accel_x_g", "h", KA),  # 0x22
    ("accel_y_g", "h", KA),
    ("accel_z_g", "h", KA),
    ("mag_x_nt", "h", 0.1),  # 0x24, units of 10 nT
    ("mag_y_nt", "h", 0.1),
    ("mag_z_nt", "h", 0.1),
    ("unit_status", "H", 1.0),  # 0x53
    ("supply_voltage_v", "H", 100.0),  # 0x50
    ("temperature_c", "h", 10.0),  # 0x52
    ("latitude_deg", "i", 1e7),  # 0x10
    ("longitude_deg", "i", 1e7),
    ("altitude_m", "i", 100.0),
    ("velocity_east_mps", "i", 100.0),  # 0x12
    ("velocity_north_mps", "i", 100.0),
    ("velocity_up_mps", "i", 100.0),
    ("gnss_latitude_deg", "i", 1e7),  # 0x30
    ("gnss_longitude_deg", "i", 1e7),
    ("gnss_altitude_m", "i", 100.0),
    ("gnss_speed_mps", "i", 100.0),  # 0x32
    ("gnss_track_deg", "H", 100.0),
    ("gnss_vertical_speed_mps", "i", 100.0),
    ("gps_ms_of_week", "I", 1.0),  # 0x01
    ("gnss_info1", "B", 1.0),  # 0x36
    ("gnss_info2", "B", 1.0),
    ("satellites", "B", 1.0),  # 0x3B
    ("position_latency_ms", "B", 1.0),  # 0xF0
    ("velocity_latency_ms", "B", 1.0),
    ("pressure_pa", "H", 0.5),  # 0x25, units of 2 Pa
    ("baro_altitude_m", "i", 100.0),
    ("new_gps", "B", 1.0),  # 0x41
)
_OPVT = struct.Struct("<" + "".join(code for _, code, _ in OPVT_FIELDS))
assert _OPVT.size == OPVT_PAYLOAD_SIZE
_U16 = struct.Struct("<H")
_HEAD = struct.Struct("<2sBBH")
_LIMITS = {
    "H": (0, 0xFFFF),
    "h": (-0x8000, 0x7FFF),
    "i": (-(2**31), 2**31 - 1),
    "I": (0, 2**32 - 1),
    "B": (0, 255),
}


@dataclass(frozen=True)
class OpvtData:
    """Every OPVT field in engineering units (names say the unit)."""

    heading_deg: float
    pitch_deg: float
    roll_deg: float
    gyro_x_dps: float = 0.0
    gyro_y_dps: float = 0.0
    gyro_z_dps: float = 0.0
    accel_x_g: float = 0.0
    accel_y_g: float = 0.0
    accel_z_g: float = 1.0
    mag_x_nt: float = 0.0
    mag_y_nt: float = 0.0
    mag_z_nt: float = 0.0
    unit_status: int = 0
    supply_voltage_v: float = 12.0
    temperature_c: float = 25.0
    latitude_deg: float = 0.0
    longitude_deg: float = 0.0
    altitude_m: float = 0.0
    velocity_east_mps: float = 0.0
    velocity_north_mps: float = 0.0
    velocity_up_mps: float = 0.0
    gnss_latitude_deg: float = 0.0
    gnss_longitude_deg: float = 0.0
    gnss_altitude_m: float = 0.0
    gnss_speed_mps: float = 0.0
    gnss_track_deg: float = 0.0
    gnss_vertical_speed_mps: float = 0.0
    gps_ms_of_week: int = 0
    gnss_info1: int = 0
    gnss_info2: int = 0
    satellites: int = 0
    position_latency_ms: int = 0
    velocity_latency_ms: int = 0
    pressure_pa: float = 101325.0
    baro_altitude_m: float = 0.0
    new_gps: int = 0


@dataclass(frozen=True)
class ImuExtras:
    """The OPVT fields an :class:`InsSolution` does not hold (sensors, GNSS, housekeeping)."""

    gyro_dps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_g: tuple[float, float, float] = (0.0, 0.0, 1.0)
    mag_nt: tuple[float, float, float] = (20000.0, -5000.0, 45000.0)
    supply_voltage_v: float = 12.0
    temperature_c: float = 25.0
    gnss_position: tuple[float, float, float] | None = None  # lat, lon, alt; None = the solution's
    gnss_info1: int = 0x04
    gnss_info2: int = 0x32
    satellites: int = 14
    position_latency_ms: int = 10
    velocity_latency_ms: int = 10
    pressure_pa: float = 98600.0
    baro_altitude_m: float | None = None
    new_gps: int = 0


def checksum(data: bytes | bytearray | memoryview) -> int:
    """16-bit additive checksum of ``data`` (type byte through the end of the payload)."""
    return sum(data) & 0xFFFF


def build_frame(msg_type: int, msg_id: int, payload: bytes) -> bytes:
    """Wrap a payload: header, type, id, length (= total - 2), payload, checksum."""
    body = bytes((msg_type, msg_id)) + _U16.pack(len(payload) + 6) + payload
    return HEADER + body + _U16.pack(checksum(body))


def build_command(code: int, argument: bytes = b"") -> bytes:
    """A host -> INS command frame (type 0, id 0, the command byte first in the payload)."""
    return build_frame(TYPE_COMMAND, 0x00, bytes((code,)) + argument)


def _quantise(value: float, code: str, scale: float, name: str) -> int:
    raw = round(value * scale)
    if name.endswith("heading_deg") or name == "gnss_track_deg":
        raw %= 36000
    lo, hi = _LIMITS[code]
    if not lo <= raw <= hi:
        raise ProtocolError(f"OPVT: field {name} = {value} does not fit its {code} encoding")
    return raw


def encode_opvt_payload(data: OpvtData) -> bytes:
    """The 92-byte OPVT payload of ``data`` (values rounded to each field's resolution)."""
    raws = [_quantise(float(getattr(data, n)), c, s, n) for n, c, s in OPVT_FIELDS]
    return _OPVT.pack(*raws)


def opvt_data(sol: InsSolution, extras: ImuExtras | None = None) -> OpvtData:
    """Combine a solution and the sensor extras into the OPVT field set."""
    ex = extras or ImuExtras()
    ms = sol.gps_ms_of_week if sol.gps_ms_of_week >= 0 else utc_ns_to_gps_time(sol.device_time_ns)[1]
    ve, vn, vu = (0.0 if v != v else v for v in sol.velocity_enu_mps)
    glat, glon, galt = ex.gnss_position or (sol.latitude_deg, sol.longitude_deg, sol.altitude_m)
    return OpvtData(
        heading_deg=sol.yaw_deg % 360.0,
        pitch_deg=sol.pitch_deg,
        roll_deg=sol.roll_deg,
        gyro_x_dps=ex.gyro_dps[0],
        gyro_y_dps=ex.gyro_dps[1],
        gyro_z_dps=ex.gyro_dps[2],
        accel_x_g=ex.accel_g[0],
        accel_y_g=ex.accel_g[1],
        accel_z_g=ex.accel_g[2],
        mag_x_nt=ex.mag_nt[0],
        mag_y_nt=ex.mag_nt[1],
        mag_z_nt=ex.mag_nt[2],
        unit_status=sol.status,
        supply_voltage_v=ex.supply_voltage_v,
        temperature_c=ex.temperature_c,
        latitude_deg=sol.latitude_deg,
        longitude_deg=sol.longitude_deg,
        altitude_m=sol.altitude_m,
        velocity_east_mps=ve,
        velocity_north_mps=vn,
        velocity_up_mps=vu,
        gnss_latitude_deg=glat,
        gnss_longitude_deg=glon,
        gnss_altitude_m=galt,
        gnss_speed_mps=math.hypot(ve, vn),
        gnss_track_deg=math.degrees(math.atan2(ve, vn)) % 360.0,
        gnss_vertical_speed_mps=vu,
        gps_ms_of_week=ms,
        gnss_info1=ex.gnss_info1,
        gnss_info2=ex.gnss_info2,
        satellites=ex.satellites,
        position_latency_ms=ex.position_latency_ms,
        velocity_latency_ms=ex.velocity_latency_ms,
        pressure_pa=ex.pressure_pa,
        baro_altitude_m=sol.altitude_m if ex.baro_altitude_m is None else ex.baro_altitude_m,
        new_gps=ex.new_gps,
    )


def encode_opvt(sol: InsSolution, extras: ImuExtras | None = None) -> bytes:
    """One complete 100-byte OPVT data frame for ``sol``."""
    return build_frame(TYPE_DATA, ID_OPVT, encode_opvt_payload(opvt_data(sol, extras)))


def decode_opvt_payload(payload: bytes | bytearray | memoryview) -> OpvtData:
    """The 92-byte payload -> :class:`OpvtData`; raises :class:`ProtocolError` on a wrong size."""
    if len(payload) != OPVT_PAYLOAD_SIZE:
        raise ProtocolError(f"OPVT: payload of {len(payload)} bytes, expected {OPVT_PAYLOAD_SIZE}")
    raws = _OPVT.unpack(payload)
    values = {}
    for (name, code, scale), raw in zip(OPVT_FIELDS, raws, strict=True):
        values[name] = raw if (scale == 1.0 and code in "BI") or name == "unit_status" else raw / scale
    return OpvtData(**values)


def solution_from_opvt(data: OpvtData, reference_ns: int) -> InsSolution:
    """An :class:`InsSolution` from OPVT fields; the GPS week is the one nearest ``reference_ns``."""
    return InsSolution(
        device_time_ns=resolve_ms_of_week(data.gps_ms_of_week, reference_ns),
        roll_deg=data.roll_deg,
        pitch_deg=data.pitch_deg,
        yaw_deg=data.heading_deg,
        latitude_deg=data.latitude_deg,
        longitude_deg=data.longitude_deg,
        altitude_m=data.altitude_m,
        velocity_enu_mps=(data.velocity_east_mps, data.velocity_north_mps, data.velocity_up_mps),
        gps_ms_of_week=data.gps_ms_of_week,
        status=data.unit_status,
    )


def decode_opvt(frame: bytes | bytearray | memoryview, *, reference_ns: int | None = None) -> InsSolution:
    """Decode one complete OPVT frame (header to checksum); raises :class:`ProtocolError`."""
    if len(frame) != OPVT_FRAME_SIZE:
        raise ProtocolError(f"OPVT: frame of {len(frame)} bytes, expected {OPVT_FRAME_SIZE}")
    header, msg_type, msg_id, length = _HEAD.unpack_from(frame, 0)
    if header != HEADER:
        raise ProtocolError(f"OPVT: offset 0 header {header.hex()} is not aa55")
    if msg_type != TYPE_DATA or msg_id != ID_OPVT:
        raise ProtocolError(f"OPVT: offset 2 type/id {msg_type:#04x}/{msg_id:#04x}, expected 0x01/0x52")
    if length != OPVT_FRAME_SIZE - 2:
        raise ProtocolError(f"OPVT: offset 4 length {length}, expected {OPVT_FRAME_SIZE - 2}")
    (got,) = _U16.unpack_from(frame, OPVT_FRAME_SIZE - 2)
    want = checksum(memoryview(frame)[2 : OPVT_FRAME_SIZE - 2])
    if got != want:
        raise ProtocolError(f"OPVT: offset {OPVT_FRAME_SIZE - 2} checksum {got:#06x}, computed {want:#06x}")
    data = decode_opvt_payload(memoryview(frame)[6 : OPVT_FRAME_SIZE - 2])
    return solution_from_opvt(data, time.time_ns() if reference_ns is None else reference_ns)


@dataclass
class FrameStats:
    """Counters of a :class:`FrameParser`."""

    frames: int = 0
    bad_checksum: int = 0
    bad_length: int = 0
    garbage_bytes: int = 0
    resyncs: int = 0
    unsupported: dict[int, int] = field(default_factory=dict)


class FrameParser:
    """Streaming Inertial Labs frame parser: feed byte chunks, get (frame bytes, InsSolution)."""

    def __init__(self, *, max_length: int = MAX_FRAME_LENGTH) -> None:
        self._buf = bytearray()
        self._max_length = max_length
        self.stats = FrameStats()

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def _skip(self, n: int) -> None:
        del self._buf[:n]
        self.stats.garbage_bytes += n

    def feed(
        self, data: bytes | bytearray | memoryview, *, reference_ns: int | None = None
    ) -> Iterator[tuple[bytes, InsSolution]]:
        """Consume a chunk and yield every complete, valid OPVT frame it completes.

        ``reference_ns`` (UTC, default: now) resolves the GPS week of the ms-of-week stamp.
        """
        buf = self._buf
        buf += data
        stats = self.stats
        while True:
            start = buf.find(HEADER)
            if start < 0:
                keep = 1 if buf[-1:] == b"\xaa" else 0
                if len(buf) > keep:
                    self._skip(len(buf) - keep)
                return
            if start > 0:
                self._skip(start)
                stats.resyncs += 1
            if len(buf) < 6:
                return
            _, msg_type, msg_id, length = _HEAD.unpack_from(buf, 0)
            if length < 6 or length > self._max_length or msg_type > TYPE_DATA:
                stats.bad_length += 1
                self._skip(2)
                continue
            total = length + 2
            if len(buf) < total:
                return
            (got,) = _U16.unpack_from(buf, total - 2)
            if got != (sum(memoryview(buf)[2 : total - 2]) & 0xFFFF):
                stats.bad_checksum += 1
                self._skip(2)
                continue
            frame = bytes(buf[:total])
            del buf[:total]
            if msg_id != ID_OPVT or msg_type != TYPE_DATA:
                stats.unsupported[msg_id] = stats.unsupported.get(msg_id, 0) + 1
                continue
            if total != OPVT_FRAME_SIZE:
                stats.bad_length += 1
                continue
            opvt = decode_opvt_payload(memoryview(frame)[6:-2])
            stats.frames += 1
            ref = time.time_ns() if reference_ns is None else reference_ns
            yield frame, solution_from_opvt(opvt, ref)
