"""VLP-16 data packet fields: the 1206-byte UDP payload sent to port 2368 (docs/sensors.md).

Layout (little-endian): 12 blocks of 100 bytes, each the flag ``ff ee``, a uint16 azimuth in 0.01
degree and 32 channels of (uint16 distance, uint8 reflectivity); then at offset 1200 a uint32 of
microseconds since the top of the hour, at 1204 the return mode and at 1205 the product id.
The position packet's fields live in :mod:`recorder.protocols.position`.
"""

from __future__ import annotations

import struct

from recorder.protocols.position import POSITION_PACKET_SIZE, position_packet_problem

DATA_SIZE = 1206
DATA_PORT = 2368
BLOCKS = 12
BLOCK_SIZE = 100
BLOCK_FLAG = b"\xff\xee"
DATA_TOH_OFFSET = 1200
RETURN_MODE_OFFSET = 1204
PRODUCT_ID_OFFSET = 1205
POSITION_SIZE = POSITION_PACKET_SIZE
POSITION_TOH_OFFSET = 198

PRODUCT_ID_HDL32E = 0x21
"""Also written by early-firmware VLP-16 units."""
PRODUCT_ID_VLP16 = 0x22
RETURN_MODE_BYTE = {"strongest": 0x37, "last": 0x38, "dual": 0x39}
"""Return mode name -> the byte at :data:`RETURN_MODE_OFFSET`."""

_U32 = struct.Struct("<I")


def top_of_hour_us(packet: bytes) -> int:
    """The packet's timestamp: microseconds since the top of the hour (offset 1200, uint32 LE)."""
    return int(_U32.unpack_from(packet, DATA_TOH_OFFSET)[0])


def position_top_of_hour_us(packet: bytes) -> int:
    """A position packet's timestamp: microseconds since the top of the hour (offset 198, uint32 LE)."""
    return int(_U32.unpack_from(packet, POSITION_TOH_OFFSET)[0])


def first_azimuth(packet: bytes) -> int:
    """Azimuth of block 0 in 0.01 degree (offset 2, uint16 LE)."""
    return packet[2] | (packet[3] << 8)


def check_data_packet(packet: bytes) -> str | None:
    """Why ``packet`` is not a VLP-16 data packet (size, block flags), or None if it is.

    Azimuths are not checked: real sensors write 36000 now and then (a wrap inside a packet).
    """
    if len(packet) != DATA_SIZE:
        return f"size {len(packet)} bytes, expected {DATA_SIZE}"
    for b in range(BLOCKS):
        o = BLOCK_SIZE * b
        if packet[o : o + 2] != BLOCK_FLAG:
            return f"block {b}: flag {packet[o : o + 2].hex()} at offset {o}, expected ffee"
    return None


def check_position_packet(packet: bytes) -> str | None:
    """Why ``packet`` is not a VLP-16 position packet (size, fields, NMEA sentence and checksum:
    :func:`recorder.protocols.position.position_packet_problem`), or None if it is."""
    if len(packet) != POSITION_SIZE:
        return f"size {len(packet)} bytes, expected {POSITION_SIZE}"
    return position_packet_problem(packet)
