"""Read a drive record by record, checking every chunk's CRC and stepping over damage.

This is the record stream behind recover mode (:mod:`recorder.reading`). A chunk is only read as
data when its fields agree with its length, it decompresses to its stated size and the CRC-32 of
the decompressed records matches the one the writer stored. A record that fails (a damaged chunk,
a length field that points nowhere, bytes that are no record at all) is reported as a
:class:`Damage` with its file offset, and the reader scans forward for the next record that
checks out: a chunk whose CRC matches, a metadata or message-index record that parses to its exact
length, the data end or the footer. A file that simply stops (no valid record after the cut) is a
truncation, not damage: the reader keeps every complete chunk before it.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from typing import IO

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Message, Metadata, Schema

from recorder.errors import RecorderError

MCAP_MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_METADATA, OP_DATA_END = 0x07, 0x0C, 0x0F
_KNOWN = frozenset(range(0x01, 0x11))
#: Opcodes a forward scan may resume at (each fully checked before it is trusted).
_RESYNC = np.array([OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_CHUNK, OP_MESSAGE_INDEX, OP_METADATA, OP_DATA_END])
_HEAD = struct.Struct("<BQ")
_CHUNK_FIXED = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_FOOTER_LENGTH = 20
_SCAN_BLOCK = 1 << 20
_NAMES = {OP_CHUNK: "chunk", OP_METADATA: "metadata record", OP_MESSAGE_INDEX: "message index"}
_METADATA_MEND_LIMIT = 1 << 20

DataRecord = Schema | Channel | Message | Metadata


@dataclass(frozen=True)
class Damage:
    """A stretch of a drive that could not be read: ``offset`` to ``resumed_at`` (bytes).

    ``after_ns`` is the last log time read before it, ``before_ns`` the first log time of the
    chunk where reading went on (None when unknown): the messages in between are lost.
    """

    offset: int
    resumed_at: int
    what: str
    reason: str
    after_ns: int | None = None
    before_ns: int | None = None

    def where(self) -> str:
        """What is damaged, where and why."""
        return f"{self.what} at offset {self.offset} is damaged ({self.reason})"

    def describe(self) -> str:
        """One line: what, where, why, and the time span lost."""
        lost = self.resumed_at - self.offset
        if lost == 0:
            return self.where()
        span = ""
        if self.after_ns is not None and self.before_ns is not None and self.before_ns >= self.after_ns:
            span = (
                f"; messages between log time {self.after_ns / 1e9:.3f} s and {self.before_ns / 1e9:.3f} s "
                f"({(self.before_ns - self.after_ns) / 1e9:.2f} s) lost"
            )
        elif self.after_ns is not None:
            span = f"; messages after log time {self.after_ns / 1e9:.3f} s lost"
        return f"{self.where()}: {lost} bytes skipped{span}"


@dataclass
class SalvageReport:
    """What a pass found: damage, where and why it stopped, the data-section CRC when stored."""

    bytes_total: int = 0
    bytes_read: int = 0
    records: int = 0
    stopped_reason: str = ""
    damage: list[Damage] = field(default_factory=list)
    data_end_offset: int | None = None
    data_crc: int = 0


class BadRecord(RecorderError):
    """A record that does not check out: what it is and why (readers turn it into a
    :class:`Damage` or an error naming the file and offset)."""

    def __init__(self, what: str, reason: str) -> None:
        super().__init__(reason)
        self.what = what
        self.reason = reason


def _read_at(f: IO[bytes], offset: int, n: int) -> bytes:
    f.seek(offset)
    return f.read(n)


@dataclass(frozen=True)
class ChunkHead:
    """The fixed fields of a Chunk record and where its compressed records lie."""

    start_ns: int
    end_ns: int
    size: int
    crc: int
    compression: str
    records_at: int
    records_length: int


def parse_chunk_head(body: bytes | memoryview, length: int) -> ChunkHead:
    """The Chunk record's fields from its body; :class:`BadRecord` when they disagree with ``length``."""
    if len(body) < _CHUNK_FIXED.size:
        raise BadRecord("chunk", "header cut off")
    start, end, size, crc, n_name = _CHUNK_FIXED.unpack_from(body, 0)
    at = _CHUNK_FIXED.size + n_name
    if at + 8 > len(body):
        raise BadRecord("chunk", f"compression name of {n_name} bytes runs past the record")
    try:
        compression = bytes(body[_CHUNK_FIXED.size : at]).decode()
    except UnicodeDecodeError:
        raise BadRecord("chunk", "compression name is not text") from None
    (n_records,) = struct.unpack_from("<Q", body, at)
    if at + 8 + n_records != length:
        raise BadRecord("chunk", f"its records length {n_records} disagrees with its record length {length}")
    return ChunkHead(start, end, size, crc, compression, at + 8, n_records)


def chunk_data(head: ChunkHead, compressed: bytes | memoryview) -> bytes:
    """The decompressed, CRC-checked records of a chunk; :class:`BadRecord` naming what failed."""
    try:
        if head.compression == "zstd":
            import zstandard

            data = bytes(zstandard.decompress(compressed, head.size))
        elif head.compression == "lz4":
            import lz4.frame

            data = bytes(lz4.frame.decompress(compressed))
        elif head.compression == "":
            data = bytes(compressed)
        else:
            raise BadRecord("chunk", f"unknown compression {head.compression!r}")
    except BadRecord:
        raise
    except Exception as exc:  # any codec failure means damaged bytes
        raise BadRecord("chunk", f"does not decompress: {exc}") from None
    if len(data) != head.size:
        raise BadRecord("chunk", f"decompresses to {len(data)} bytes, not the {head.size} stored")
    if head.crc != 0 and zlib.crc32(data) != head.crc:
        raise BadRecord("chunk", "CRC mismatch")
    return data


def chunk_records(data: bytes) -> list[DataRecord]:
    """The Schema, Channel and Message records of decompressed chunk data (others skipped)."""
    out: list[DataRecord] = []
    pos, n = 0, len(data)
    while pos < n:
        if pos + 9 > n:
            raise BadRecord("chunk", f"record head cut off at {pos} of {n} decompressed bytes")
        op, length = _HEAD.unpack_from(data, pos)
        body = data[pos + 9 : pos + 9 + length]
        if len(body) != length:
            raise BadRecord("chunk", f"record at {pos} of its decompressed bytes runs past its end")
        out.extend(_data_record(op, body, "chunk"))
        pos += 9 + length
    return out


def _data_record(op: int, body: bytes, what: str) -> list[DataRecord]:
    """The record of ``body`` when it is one the readers use, parsed to its exact length."""
    try:
        stream = ReadDataStream(io.BytesIO(body))
        rec: DataRecord
        if op == OP_MESSAGE:
            rec = Message.read(stream, len(body))
        elif op == OP_SCHEMA:
            rec = Schema.read(stream)
        elif op == OP_CHANNEL:
            rec = Channel.read(stream)
        elif op == OP_METADATA:
            rec = Metadata.read(stream)
        else:
            return []
    except Exception as exc:  # any parse failure: damaged bytes
        raise BadRecord(what, f"record does not parse ({type(exc).__name__})") from None
    if stream.count != len(body):
        raise BadRecord(what, f"record parses to {stream.count} of its {len(body)} bytes")
    return [rec]


class RecordScanner:
    """The records of a drive file in file order, damage stepped over; see the module docstring.

    ``decode_chunks=False`` skips chunks without decompressing them (for metadata only).
    """

    def __init__(self, f: IO[bytes], size: int, *, decode_chunks: bool = True) -> None:
        self._f = f
        self._size = size
        self._decode = decode_chunks
        self.report = SalvageReport(bytes_total=size)
        self._last_ns: int | None = None
        self._open_damage: int | None = None  # damage whose end time the next chunk gives

    def records(self) -> Iterator[DataRecord]:
        """Schemas, channels, messages and metadata records, until the footer or the file's end."""
        pos = len(MCAP_MAGIC)
        while True:
            if pos + 9 > self._size:
                self.report.stopped_reason = _cut_off(pos, self._size, "truncated record (its head)")
                return
            try:
                records, nxt, done = self._record_at(pos, trusted=True)
            except BadRecord as bad:
                after = self._last_ns
                mended = self._mend_chunk_length(pos)
                if mended is not None:
                    records, nxt, done = mended
                    self.report.damage.append(
                        Damage(pos, pos, bad.what, f"{bad.reason}; read by its own fields, nothing lost")
                    )
                    self.report.records += len(records)
                    yield from records
                    pos = self.report.bytes_read = nxt
                    continue
                resume = self._skip_to(pos)
                if resume is None:
                    kind = f"EndOfFile ({bad.what}: {bad.reason})"
                    self.report.stopped_reason = _cut_off(pos, self._size, kind)
                    return
                self.report.damage.append(Damage(pos, resume, bad.what, bad.reason, after))
                self._open_damage = len(self.report.damage) - 1
                pos = resume
                continue
            for rec in records:
                self.report.records += 1
                yield rec
            pos = nxt
            self.report.bytes_read = pos
            if done:
                self.report.stopped_reason = "footer"
                return

    def _record_at(self, pos: int, *, trusted: bool) -> tuple[list[DataRecord], int, bool]:
        """(records, next offset, whether this was the footer) of the record at ``pos``."""
        op, length = _HEAD.unpack(_read_at(self._f, pos, 9))
        if op not in _KNOWN:
            raise BadRecord("record", f"opcode 0x{op:02x} is no MCAP record")
        if length > self._size - pos - 9:
            name = _NAMES.get(op, f"record (opcode 0x{op:02x})")
            raise BadRecord(name, f"its length {length} runs past the end of the file")
        nxt = pos + 9 + length
        if op == OP_CHUNK:
            read = self._read_chunk if trusted else self._chunk
            return read(pos, length), nxt, False
        if op == OP_FOOTER:
            if length != _FOOTER_LENGTH or nxt + len(MCAP_MAGIC) != self._size:
                raise BadRecord("footer", "not where the file ends")
            return [], nxt, True
        if op == OP_DATA_END:
            if length != 4:
                raise BadRecord("data end", f"length {length}, not 4")
            (self.report.data_crc,) = struct.unpack("<I", _read_at(self._f, pos + 9, 4))
            self.report.data_end_offset = pos
            return [], nxt, False
        if op == OP_MESSAGE_INDEX:
            body = _read_at(self._f, pos + 9, min(length, 6))
            if length < 6 or length != 6 + struct.unpack_from("<I", body, 2)[0]:
                raise BadRecord("message index", "its entries length disagrees with its record length")
            return [], nxt, False
        if op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_METADATA):
            what = {OP_METADATA: "metadata record"}.get(op, "record")
            return _data_record(op, _read_at(self._f, pos + 9, length), what), nxt, False
        if not trusted:
            raise BadRecord("record", "not a record to resume at")
        return [], nxt, False  # header, indexes, statistics: not needed for reading data

    def _mend_chunk_length(self, pos: int) -> tuple[list[DataRecord], int, bool] | None:
        """A chunk or metadata record whose record length field alone is damaged: read it by the
        length its own fields give, when it then checks out (a chunk's CRC, the next record
        parsing right after it); else None."""
        op = _read_at(self._f, pos, 1)
        if op == bytes((OP_CHUNK,)):
            fixed = _read_at(self._f, pos + 9, _CHUNK_FIXED.size)
            if len(fixed) < _CHUNK_FIXED.size:
                return None
            n_name = _CHUNK_FIXED.unpack(fixed)[4]
            raw = _read_at(self._f, pos + 9 + _CHUNK_FIXED.size + n_name, 8)
            if len(raw) < 8:
                return None
            length = _CHUNK_FIXED.size + n_name + 8 + struct.unpack("<Q", raw)[0]
            if length > self._size - pos - 9:
                return None
            try:
                return self._read_chunk(pos, length), pos + 9 + length, False
            except BadRecord:
                return None
        if op == bytes((OP_METADATA,)):
            stream = ReadDataStream(io.BytesIO(_read_at(self._f, pos + 9, _METADATA_MEND_LIMIT)))
            try:
                rec = Metadata.read(stream)
                nxt = pos + 9 + stream.count
                self._record_at(nxt, trusted=False)
            except Exception:  # no metadata record by its fields, or nothing valid after it
                return None
            return [rec], nxt, False
        return None

    def _skip_to(self, pos: int) -> int | None:
        """Where to go on after the bad record at ``pos``: right after it when its length leads to
        a record that checks out, else the next such record found by scanning forward."""
        op, length = _HEAD.unpack(_read_at(self._f, pos, 9))
        nxt = pos + 9 + length
        if op in _KNOWN and nxt + 9 <= self._size:
            try:
                self._record_at(nxt, trusted=False)
                return nxt
            except BadRecord:
                pass
        return self._resync(pos + 1)

    def _chunk(self, pos: int, length: int) -> list[DataRecord]:
        if not self._decode:
            head = parse_chunk_head(_read_at(self._f, pos + 9, min(length, 4096)), length)
            records: list[DataRecord] = []
        else:
            body = memoryview(_read_at(self._f, pos + 9, length))
            head = parse_chunk_head(body, length)
            records = chunk_records(
                chunk_data(head, body[head.records_at : head.records_at + head.records_length])
            )
        return records

    def _read_chunk(self, pos: int, length: int) -> list[DataRecord]:
        """A chunk read as data: the time span of the damage before it ends where it starts."""
        records = self._chunk(pos, length)
        start, end = _CHUNK_FIXED.unpack(_read_at(self._f, pos + 9, _CHUNK_FIXED.size))[:2]
        if self._open_damage is not None:
            i, self._open_damage = self._open_damage, None
            self.report.damage[i] = replace(self.report.damage[i], before_ns=start)
        self._last_ns = end if self._last_ns is None else max(self._last_ns, end)
        return records

    def _resync(self, start: int) -> int | None:
        """The offset of the next record after ``start`` that checks out."""
        at = start
        while at + 9 <= self._size:
            block = _read_at(self._f, at, _SCAN_BLOCK + 8)
            arr = np.frombuffer(block, dtype=np.uint8)
            n = max(0, min(len(block) - 8, _SCAN_BLOCK))
            cand = np.flatnonzero(np.isin(arr[:n], _RESYNC))
            if cand.size:
                lengths = arr[cand[:, None] + np.arange(1, 9)].copy().view("<u8")[:, 0]
                cand = cand[lengths <= np.uint64(max(0, self._size - at - 9)) - cand.astype(np.uint64)]
            for c in cand.tolist():
                p = at + c
                if p + 9 > self._size:
                    break
                try:
                    self._record_at(p, trusted=False)
                except BadRecord:
                    continue
                return p
            at += _SCAN_BLOCK
        return None


def _cut_off(pos: int, size: int, kind: str) -> str:
    """Why a read stopped early (the names the mcap library's stream reader gave these cases)."""
    return f"{kind}: the file ends or breaks after offset {pos} of {size} bytes (the last complete record)"


def data_section_crc_ok(f: IO[bytes], data_end_offset: int, stored: int) -> bool | None:
    """Whether the CRC-32 of the bytes before the DataEnd record matches the stored one (None: no
    CRC stored)."""
    if stored == 0:
        return None
    crc = 0
    f.seek(0)
    left = data_end_offset
    while left > 0:
        block = f.read(min(left, _SCAN_BLOCK))
        if not block:
            return False
        crc = zlib.crc32(block, crc)
        left -= len(block)
    return crc == stored


__all__ = [
    "ChunkHead",
    "Damage",
    "RecordScanner",
    "SalvageReport",
    "chunk_data",
    "chunk_records",
    "data_section_crc_ok",
    "parse_chunk_head",
]
