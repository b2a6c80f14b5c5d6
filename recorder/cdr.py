"""Little-endian CDR (the ROS 2 wire encoding) as the log format's encoders and decoders use it.

Alignment is counted from the end of the 4-byte encapsulation header, as the ROS 2 serializers do.
A reader that runs out of bytes raises :class:`LogFormatError` naming the message, field and offset.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

from recorder.errors import RecorderError


class LogFormatError(RecorderError):
    """A message that does not decode as its schema says (names the field and offset)."""


CDR_HEADER = b"\x00\x01\x00\x00"
STAMP = struct.Struct("<iI")
I8 = struct.Struct("<b")
U16 = struct.Struct("<H")
I32 = struct.Struct("<i")
U32 = struct.Struct("<I")
I64 = struct.Struct("<q")
U64 = struct.Struct("<Q")
F64 = struct.Struct("<d")
NS_PER_S = 1_000_000_000


def split_ns(t_ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> (sec, nanosec) with 0 <= nanosec < 1e9 (builtin_interfaces/Time)."""
    sec, nsec = divmod(int(t_ns), NS_PER_S)
    if not -(2**31) <= sec < 2**31:
        raise ValueError(f"time {t_ns} ns does not fit builtin_interfaces/Time (int32 seconds)")
    return sec, nsec


def join_ns(sec: int, nsec: int) -> int:
    """(sec, nanosec) of a builtin_interfaces/Time -> integer nanoseconds."""
    return sec * NS_PER_S + nsec


class CdrWriter:
    """Little-endian CDR writer with alignment from the end of the encapsulation header."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(CDR_HEADER)

    def align(self, n: int) -> None:
        pad = (-(len(self.buf) - 4)) % n
        if pad:
            self.buf += b"\x00" * pad

    def pack(self, fmt: struct.Struct, align: int, *values: Any) -> None:
        self.align(align)
        self.buf += fmt.pack(*values)

    def u8(self, value: int) -> None:
        """One unsigned byte (a uint8, bool or octet field: no alignment)."""
        self.buf.append(value & 0xFF)

    def time(self, t_ns: int) -> None:
        self.pack(STAMP, 4, *split_ns(t_ns))

    def string(self, s: str) -> None:
        raw = s.encode("utf-8") + b"\x00"
        self.pack(U32, 4, len(raw))
        self.buf += raw

    def header(self, t_ns: int, frame_id: str) -> None:
        self.time(t_ns)
        self.string(frame_id)

    def f64s(self, values: Sequence[float]) -> None:
        self.align(8)
        self.buf += struct.pack(f"<{len(values)}d", *values)

    def bytes_seq(self, data: bytes) -> None:
        self.pack(U32, 4, len(data))
        self.buf += data

    def done(self) -> bytes:
        return bytes(self.buf)


class CdrReader:
    """Little-endian CDR reader that names the field and offset when the data runs short."""

    __slots__ = ("_pos", "data", "what")

    def __init__(self, data: bytes, what: str) -> None:
        if len(data) < 4 or data[1] != 1:
            raise LogFormatError(f"{what}: not little-endian CDR (header {bytes(data[:4])!r})")
        self.data = data
        self._pos = 4
        self.what = what

    @property
    def offset(self) -> int:
        """Where the next field starts: bytes from the start of the message (header included)."""
        return self._pos

    def _need(self, n: int, field_name: str) -> None:
        if self._pos + n > len(self.data):
            raise LogFormatError(
                f"{self.what}: message ends at byte {len(self.data)} while reading {field_name} "
                f"({n} bytes at offset {self._pos})"
            )

    def align(self, n: int) -> None:
        self._pos += (-(self._pos - 4)) % n

    def unpack(self, fmt: struct.Struct, align: int, field_name: str) -> tuple[Any, ...]:
        self.align(align)
        self._need(fmt.size, field_name)
        values = fmt.unpack_from(self.data, self._pos)
        self._pos += fmt.size
        return values

    def u8(self, field_name: str) -> int:
        """One unsigned byte (a uint8, bool or octet field: no alignment)."""
        self._need(1, field_name)
        value = self.data[self._pos]
        self._pos += 1
        return int(value)

    def time(self, field_name: str) -> int:
        sec, nsec = self.unpack(STAMP, 4, field_name)
        return join_ns(sec, nsec)

    def string(self, field_name: str) -> str:
        (n,) = self.unpack(U32, 4, field_name)
        self._need(n, field_name)
        raw = self.data[self._pos : self._pos + n]
        self._pos += n
        return bytes(raw).rstrip(b"\x00").decode("utf-8", errors="replace")

    def header(self, field_name: str = "header") -> tuple[int, str]:
        return self.time(field_name + ".stamp"), self.string(field_name + ".frame_id")

    def f64s(self, n: int, field_name: str) -> tuple[float, ...]:
        self.align(8)
        self._need(8 * n, field_name)
        values = struct.unpack_from(f"<{n}d", self.data, self._pos)
        self._pos += 8 * n
        return values

    def bytes_seq(self, field_name: str) -> bytes:
        (n,) = self.unpack(U32, 4, field_name)
        self._need(n, field_name)
        raw = bytes(self.data[self._pos : self._pos + n])
        self._pos += n
        return raw
