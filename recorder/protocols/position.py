"""VLP-16 position (telemetry) packet: the 512-byte UDP payload sent to port 8308.

Layout (offsets from the start of the payload, little-endian; docs/sensors.md section 2):
187..189 board temperatures (top, bottom, at ADC calibration), 190 int16 temperature change,
192 uint32 seconds since ADC calibration, 196 calibration reason, 197 calibration bit field,
198 uint32 microseconds since the top of the hour, 202 PPS status (0 absent, 1 synchronising,
2 locked, 3 error), 203 thermal shutdown flag, 204/205 temperatures at shutdown/power-up,
206..333 the NMEA sentence ($GPRMC or $GPGGA) in ASCII, NUL-padded, ending in CRLF.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

from recorder.protocols import ProtocolError

POSITION_PACKET_SIZE = 512
POSITION_PORT = 8308
NMEA_OFFSET = 206
NMEA_FIELD_SIZE = 128
TOH_US_MAX = 3_600_000_000

_STATUS = struct.Struct("<BBBhIBBIBBBB")  # offsets 187..205
_STATUS_OFFSET = 187


class PpsStatus(IntEnum):
    """PPS lock state reported in byte 202."""

    ABSENT = 0
    SYNCHRONIZING = 1
    LOCKED = 2
    ERROR = 3


@dataclass(frozen=True)
class PositionPacket:
    """The fields of one position packet that matter to the toolkit."""

    toh_us: int
    pps_status: PpsStatus
    nmea: str
    temp_top_c: int = 0
    temp_bottom_c: int = 0
    temp_adc_calibration_c: int = 0
    temp_change_c: int = 0
    seconds_since_adc_calibration: int = 0
    adc_calibration_reason: int = 0
    adc_flags: int = 0
    thermal_shutdown: int = 0
    temp_at_shutdown_c: int = 0
    temp_at_powerup_c: int = 0


def encode_position_packet(packet: PositionPacket) -> bytes:
    """Build the 512-byte payload. The NMEA sentence gets CRLF appended if it lacks one."""
    if not 0 <= packet.toh_us < TOH_US_MAX:
        raise ProtocolError(f"position packet: toh_us {packet.toh_us} outside [0, 3.6e9)")
    nmea = packet.nmea
    if nmea and not nmea.endswith("\r\n"):
        nmea += "\r\n"
    raw_nmea = nmea.encode("ascii")
    if len(raw_nmea) > NMEA_FIELD_SIZE:
        raise ProtocolError(f"position packet: NMEA sentence of {len(raw_nmea)} bytes exceeds 128")
    buf = bytearray(POSITION_PACKET_SIZE)
    _STATUS.pack_into(
        buf,
        _STATUS_OFFSET,
        packet.temp_top_c,
        packet.temp_bottom_c,
        packet.temp_adc_calibration_c,
        packet.temp_change_c,
        packet.seconds_since_adc_calibration,
        packet.adc_calibration_reason,
        packet.adc_flags,
        packet.toh_us,
        int(packet.pps_status),
        packet.thermal_shutdown,
        packet.temp_at_shutdown_c,
        packet.temp_at_powerup_c,
    )
    buf[NMEA_OFFSET : NMEA_OFFSET + len(raw_nmea)] = raw_nmea
    return bytes(buf)


def position_packet_problem(payload: bytes | bytearray | memoryview) -> str | None:
    """Why ``payload`` is no VLP-16 position packet (size, fields, NMEA), or None if it is one.

    The NMEA field must be NUL-padded ASCII holding one sentence whose checksum matches, or be
    empty: a VLP-16 with no GPS receiver attached sends position packets with an all-NUL field
    (every position packet of both real captures in the test data).
    """
    from recorder.protocols.nmea import split_sentence

    try:
        packet = decode_position_packet(payload)
    except ProtocolError as exc:
        return str(exc).removeprefix("position packet: ")
    field = bytes(payload[NMEA_OFFSET : NMEA_OFFSET + NMEA_FIELD_SIZE])
    end = field.find(b"\0")
    if end >= 0 and field[end:].strip(b"\0"):
        return f"offset {NMEA_OFFSET + end}: bytes after the NMEA sentence's NUL padding"
    if not packet.nmea:
        return None
    try:
        split_sentence(packet.nmea)
    except ProtocolError as exc:
        return f"offset {NMEA_OFFSET}: {exc}"
    return None


def decode_position_packet(payload: bytes | bytearray | memoryview) -> PositionPacket:
    """Parse a 512-byte payload; raises :class:`ProtocolError` on a wrong size or bad field."""
    if len(payload) != POSITION_PACKET_SIZE:
        raise ProtocolError(f"position packet: expected {POSITION_PACKET_SIZE} bytes, got {len(payload)}")
    (ttop, tbot, tadc, tchg, secs, reason, flags, toh, pps, thermal, tshut, tpow) = _STATUS.unpack_from(
        payload, _STATUS_OFFSET
    )
    if toh >= TOH_US_MAX:
        raise ProtocolError(f"position packet: offset 198 toh_us {toh} beyond one hour")
    if pps > 3:
        raise ProtocolError(f"position packet: offset 202 PPS status {pps} not in 0..3")
    field = bytes(payload[NMEA_OFFSET : NMEA_OFFSET + NMEA_FIELD_SIZE]).split(b"\0", 1)[0]
    try:
        nmea = field.decode("ascii").rstrip("\r\n")
    except UnicodeDecodeError as exc:
        raise ProtocolError(f"position packet: offset {NMEA_OFFSET + exc.start} NMEA byte not ASCII") from exc
    return PositionPacket(
        toh_us=toh,
        pps_status=PpsStatus(pps),
        nmea=nmea,
        temp_top_c=ttop,
        temp_bottom_c=tbot,
        temp_adc_calibration_c=tadc,
        temp_change_c=tchg,
        seconds_since_adc_calibration=secs,
        adc_calibration_reason=reason,
        adc_flags=flags,
        thermal_shutdown=thermal,
        temp_at_shutdown_c=tshut,
        temp_at_powerup_c=tpow,
    )
