"""Low-level reading of canopycorr drives, shared by ``info`` and the replay.

A drive closed cleanly has an MCAP summary: it is read with the seeking reader (chunk indexes,
time-range seeks). A drive that lost its summary (``kill -9``, power cut, disk full) is read in
*recover* mode: records are streamed from the start until the file ends, keeping every complete
chunk. Either way messages come out in log-time order with bounded memory: the seeking reader
merges chunks by their time ranges, recover mode sorts within a sliding window.

Damage: every chunk's CRC is checked before its messages are used, and the summary's CRC before
the summary is trusted. The seeking reader stops at the first damaged chunk with a
:class:`DamagedDriveError` naming its offset; recover mode (:mod:`recorder.salvage`) skips it,
lists it in ``report.damage`` with the time span lost, and reads on from the next record that
checks out. A summary that is damaged is never used: plain reading refuses the file, recover mode
reads it record by record.
"""

from __future__ import annotations

import heapq
import itertools
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.summary import Summary
from mcap.writer import Writer

from recorder import logformat as lf
from recorder.clock import vlp16_device_time_ns
from recorder.errors import RecorderError
from recorder.salvage import MCAP_MAGIC, Damage, RecordScanner, data_section_crc_ok
from recorder.writer import COMPRESSIONS

#: Errors the mcap library, its codecs and struct raise on damaged bytes.
_DAMAGE_ERRORS = (McapError, struct.error, ValueError, KeyError, IndexError, OverflowError, EOFError)
_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary start, summary offset start, summary crc
_DATA_END = struct.Struct("<BQI")  # opcode, length, data-section crc


class DriveReadError(RecorderError):
    """A file that cannot be read as a drive (names the file and what is wrong)."""


class DamagedDriveError(DriveReadError):
    """A drive with a damaged chunk or record, named by its offset (recover mode skips it)."""


def _footer(f: IO[bytes], size: int) -> tuple[int, int] | None:
    """(summary start, summary crc) from the footer; None when the file ends in no footer."""
    tail = _FOOTER.size + len(MCAP_MAGIC)
    if size < len(MCAP_MAGIC) + tail:
        return None
    f.seek(size - tail)
    raw = f.read(tail)
    op, length, start, _offsets, crc = _FOOTER.unpack_from(raw)
    if raw[-len(MCAP_MAGIC) :] != MCAP_MAGIC or op != 0x02 or length != 20:
        return None  # not closed cleanly
    return start, crc


def read_summary(f: IO[bytes], size: int) -> tuple[Summary | None, str | None]:
    """(summary, problem) of an open drive: the summary when present and its CRC matches; else
    None and, when it is there but damaged, a line saying where and what."""
    footer = _footer(f, size)
    if footer is None or footer[0] == 0:
        return None, None
    start, crc = footer
    footer_at = size - _FOOTER.size - len(MCAP_MAGIC)
    if not len(MCAP_MAGIC) <= start <= footer_at:
        return None, f"the footer at offset {footer_at} is damaged (summary offset {start} outside the file)"
    if crc != 0:
        f.seek(start)
        got = zlib.crc32(f.read(footer_at + _FOOTER.size - 4 - start))
        if got != crc:
            return None, f"the summary at offset {start} is damaged (CRC mismatch)"
    try:
        f.seek(0)
        return SeekingReader(f).get_summary(), None
    except _DAMAGE_ERRORS as e:
        return None, f"the summary at offset {start} is damaged ({type(e).__name__}: {e})"
    finally:
        f.seek(0)


@dataclass(frozen=True)
class DriveMessage:
    """One message as stored: topic, schema name, MCAP times (ns) and the CDR bytes."""

    topic: str
    schema: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes

    def decode(self) -> Any:
        """Decode with the log format's decoder for this schema."""
        try:
            decoder = lf.DECODERS[self.schema]
        except KeyError:
            raise DriveReadError(f"topic {self.topic}: no decoder for schema {self.schema!r}") from None
        return decoder(self.data)


@dataclass
class RecoverReport:
    """What a recover-mode pass found: how far the file read and why it stopped.

    ``bytes_read`` is the offset just past the last complete record; ``stopped_reason`` is
    ``"footer"`` for a complete file, else what cut the read short and where.
    """

    bytes_total: int = 0
    stopped_reason: str = ""
    out_of_order: int = 0
    records: int = field(default=0)
    bytes_read: int = 0
    damage: list[Damage] = field(default_factory=list)
    """Damaged chunks and records skipped, in file order."""
    orphans: int = 0
    """Messages whose channel record was lost (skipped)."""
    data_end_offset: int | None = None
    """Offset of the DataEnd record and the data-section CRC it stores (0: none stored)."""
    data_crc: int = 0


class Drive:
    """An open drive file. Use :func:`open_drive`; a context manager."""

    def __init__(
        self, path: str | Path, *, recover: bool | None = None, reorder_window_s: float = 2.0
    ) -> None:
        self.path = Path(path)
        try:
            self._file: IO[bytes] = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        except OSError as e:
            raise DriveReadError(f"{self.path}: cannot open ({e.strerror})") from None
        magic = self._file.read(len(MCAP_MAGIC))
        self._file.seek(0)
        if magic != MCAP_MAGIC:
            self._file.close()
            if not magic:
                raise DriveReadError(f"{self.path}: empty file (0 bytes), not an MCAP drive")
            if MCAP_MAGIC.startswith(magic):
                raise DriveReadError(f"{self.path}: cut off after {len(magic)} bytes, inside the MCAP magic")
            raise DriveReadError(f"{self.path}: not an MCAP file (magic {magic!r} at offset 0)")
        self._size = os.fstat(self._file.fileno()).st_size
        self._summary, self.summary_problem = read_summary(self._file, self._size)
        self.has_summary = self._summary is not None
        self.recover = (not self.has_summary) if recover is None else recover
        if not self.has_summary and not self.recover:
            self._file.close()
            if self.summary_problem is not None:
                raise DamagedDriveError(
                    f"{self.path}: {self.summary_problem}; use --recover to read it record by record"
                )
            raise DriveReadError(f"{self.path}: no summary (not closed cleanly); read it in recover mode")
        self._reorder_window_ns = int(reorder_window_s * 1e9)
        self.report = RecoverReport()
        self._seeking = SeekingReader(self._file, validate_crcs=True) if not self.recover else None
        if self._seeking is not None:
            self._seeking._summary = self._summary  # the CRC-checked summary, read once

    @property
    def summary(self) -> Summary | None:
        """The CRC-checked summary, read once when the drive was opened (None without one)."""
        return self._summary

    def __enter__(self) -> Drive:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        self._file.close()

    # --- streaming (recover mode) ------------------------------------------------------------------
    def _stream_records(self, *, emit_chunks: bool = False) -> Iterator[Any]:
        """Schemas, channels, messages and metadata from the start until the footer or the file's
        end, CRC-checked, damaged stretches skipped (``emit_chunks``: chunks not decompressed)."""
        f = open(self.path, "rb")  # noqa: SIM115 - closed below
        scanner = RecordScanner(f, self._size, decode_chunks=not emit_chunks)
        self.report = RecoverReport(bytes_total=self._size, damage=scanner.report.damage)
        try:
            for rec in scanner.records():
                self.report.records = scanner.report.records
                self.report.bytes_read = scanner.report.bytes_read
                yield rec
        finally:
            self.report.bytes_read = scanner.report.bytes_read
            self.report.stopped_reason = scanner.report.stopped_reason
            self.report.data_end_offset = scanner.report.data_end_offset
            self.report.data_crc = scanner.report.data_crc
            f.close()

    def _damaged(self, error: Exception | str) -> DamagedDriveError:
        """The error for a read that failed on damaged bytes (or a failed check, ``error`` then
        saying which): the first damaged chunk or record a scan of the file finds, by offset."""
        with open(self.path, "rb") as f:
            scanner = RecordScanner(f, self._size)
            for _ in scanner.records():
                if scanner.report.damage:
                    break
        if scanner.report.damage:
            where = scanner.report.damage[0].where()
        elif isinstance(error, str):
            where = error
        else:
            where = f"the file is damaged ({type(error).__name__}: {error})"
        return DamagedDriveError(f"{self.path}: {where}; use --recover to skip it")

    def data_crc_ok(self) -> bool | None:
        """Whether the data-section CRC (when the writer stored one) matches: it also covers the
        header, metadata and message-index records, which have no CRC of their own. None when no
        CRC is stored or no DataEnd record was found (recover mode: after a full pass)."""
        at = self.report.data_end_offset
        footer = _footer(self._file, self._size)
        if self._summary is not None and footer is not None:
            at = footer[0] - _DATA_END.size  # the DataEnd record lies right before the summary
        if at is None or at < len(MCAP_MAGIC):
            return None
        with open(self.path, "rb") as f:
            f.seek(at)
            raw = f.read(_DATA_END.size)
            if len(raw) < _DATA_END.size:
                return None
            op, length, crc = _DATA_END.unpack(raw)
            if op != 0x0F or length != 4:
                return None
            return data_section_crc_ok(f, at, crc)

    def known_channels(self) -> tuple[dict[int, str], dict[int, tuple[str, str]]]:
        """Schema names and (topic, schema) of the channels the CRC-checked summary lists (empty
        without one): recover mode knows the channels even when the chunk defining them is lost."""
        if self._summary is None:
            return {}, {}
        schemas = {i: sc.name for i, sc in self._summary.schemas.items()}
        channels = self._summary.channels
        return schemas, {i: (c.topic, schemas.get(c.schema_id, "")) for i, c in channels.items()}

    # --- summary-level facts -----------------------------------------------------------------------
    def topics(self) -> dict[str, str]:
        """topic -> schema name for every channel in the file."""
        if self._seeking is not None:
            s = self._summary
            assert s is not None
            return {
                c.topic: (s.schemas[c.schema_id].name if c.schema_id in s.schemas else "")
                for c in s.channels.values()
            }
        schemas, known = self.known_channels()
        out = {topic: schema for topic, schema in known.values()}
        for rec in self._stream_records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                out[rec.topic] = schemas.get(rec.schema_id, "")
        return out

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (a later record of the same name updates the earlier one)."""
        out: dict[str, dict[str, str]] = {}
        records: Iterable[Metadata]
        if self._seeking is not None:
            records = self._seeking.iter_metadata()
        else:
            records = (r for r in self._stream_records(emit_chunks=True) if isinstance(r, Metadata))
        try:
            for m in records:
                out.setdefault(m.name, {}).update(m.metadata)
        except Exception as e:  # the mcap library's errors on damaged bytes
            raise self._damaged(e) from None
        return out

    def message_counts(self) -> dict[str, int]:
        """Messages per topic (from the summary statistics, or counted in recover mode)."""
        if self._seeking is not None:
            s = self._summary
            if s is None or s.statistics is None:
                raise DriveReadError(f"{self.path}: the summary holds no statistics")
            by_id = s.statistics.channel_message_counts
            return {c.topic: int(by_id.get(cid, 0)) for cid, c in s.channels.items()}
        counts: dict[str, int] = {}
        for m in self.messages():
            counts[m.topic] = counts.get(m.topic, 0) + 1
        return counts

    # --- messages ----------------------------------------------------------------------------------
    def messages(
        self,
        topics: Iterable[str] | None = None,
        *,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[DriveMessage]:
        """Messages of ``topics`` (all when None), ``start_ns <= log_time < end_ns``, in log-time order."""
        wanted = set(topics) if topics is not None else None
        if self._seeking is not None:
            messages = self._seeking.iter_messages(
                topics=sorted(wanted) if wanted is not None else None,
                starting_at=start_ns,
                ending_before=end_ns,
                log_time_order=True,
            )
            while True:
                try:
                    schema, channel, msg = next(messages)
                except StopIteration:
                    return
                except Exception as e:  # the mcap library's and its codecs' errors on damaged bytes
                    raise self._damaged(e) from None
                yield DriveMessage(
                    channel.topic,
                    schema.name if schema is not None else "",
                    msg.log_time,
                    msg.publish_time,
                    msg.sequence,
                    msg.data,
                )
        yield from self._recover_messages(wanted, start_ns, end_ns)

    def _recover_messages(
        self, wanted: set[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[DriveMessage]:
        schemas, channels = self.known_channels()
        heap: list[tuple[int, int, DriveMessage]] = []
        counter = 0
        last_out = -1
        window = self._reorder_window_ns
        for rec in self._stream_records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
            elif isinstance(rec, Message):
                if rec.channel_id not in channels:
                    self.report.orphans += 1
                    continue
                topic, schema = channels[rec.channel_id]
                if wanted is not None and topic not in wanted:
                    continue
                t = rec.log_time
                if (start_ns is not None and t < start_ns) or (end_ns is not None and t >= end_ns):
                    continue
                counter += 1
                heapq.heappush(
                    heap,
                    (t, counter, DriveMessage(topic, schema, t, rec.publish_time, rec.sequence, rec.data)),
                )
                while heap and heap[0][0] <= t - window:
                    out = heapq.heappop(heap)[2]
                    if out.log_time_ns < last_out:
                        self.report.out_of_order += 1
                    last_out = out.log_time_ns
                    yield out
        while heap:
            out = heapq.heappop(heap)[2]
            if out.log_time_ns < last_out:
                self.report.out_of_order += 1
            last_out = out.log_time_ns
            yield out

    def decoded(
        self,
        topics: Iterable[str] | None = None,
        *,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[tuple[DriveMessage, Any]]:
        """Like :meth:`messages`, with each message decoded by the log format's decoder."""
        for m in self.messages(topics, start_ns=start_ns, end_ns=end_ns):
            yield m, m.decode()


def open_drive(path: str | Path, *, recover: bool | None = None, reorder_window_s: float = 2.0) -> Drive:
    """Open a drive: seeking when the summary is there, recover mode otherwise (or when ``recover``)."""
    return Drive(path, recover=recover, reorder_window_s=reorder_window_s)


def check_integrity(path: str | Path, *, recover: bool) -> tuple[str, ...]:
    """What is damaged in a drive, checked before it is read as data.

    Plain (``recover=False``): a data-section CRC that does not match (it also covers the metadata
    and index records, which have no CRC of their own) is a :class:`DamagedDriveError`; damaged
    chunks are found as they are read. Recover: one line per damaged chunk or record a full pass
    skips (offset, why, time span lost), and the data-section CRC's verdict when it fails.
    """
    with open_drive(path, recover=recover) as drive:
        return drive_integrity(drive)


def drive_integrity(drive: Drive) -> tuple[str, ...]:
    """:func:`check_integrity` on a drive already open (its mode decides plain or recover)."""
    if not drive.recover:
        if drive.data_crc_ok() is False:
            raise drive._damaged(
                "data-section CRC mismatch (header, metadata or index bytes differ from what was "
                "written; every chunk checks out)"
            )
        return ()
    for _ in drive._stream_records():
        pass
    lines = [d.describe() for d in drive.report.damage]
    if drive.summary_problem is not None:
        lines.insert(0, drive.summary_problem)
    if not lines and drive.data_crc_ok() is False:  # the CRC covers the chunks too
        lines.append("data-section CRC mismatch: header, metadata or index bytes differ")
    return tuple(lines)


def iter_decoded(
    path: str | Path,
    topics: Iterable[str],
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    recover: bool | None = None,
) -> Iterator[tuple[DriveMessage, Any]]:
    """Convenience: open, iterate decoded messages of ``topics`` in log-time order, close."""
    with open_drive(path, recover=recover) as drive:
        yield from drive.decoded(topics, start_ns=start_ns, end_ns=end_ns)


def repair_drive(src: str | Path, dst: str | Path, *, compression: str = "zstd") -> dict[str, int]:
    """Rewrite every complete record of a drive that lost its summary into a new, indexed file.

    Tools without a recover mode (rosbags, ROS 2) then read it. Schemas, channels, messages (in
    file order, times untouched) and metadata records are copied; damaged chunks and records are
    skipped (as recover mode does) and listed in the repair record. Returns messages per topic.
    """
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise DriveReadError(f"{src}: repair needs a different output file")
    counts: dict[str, int] = {}
    with open_drive(src, recover=True) as drive, open(dst, "wb") as f:
        w = Writer(f, compression=COMPRESSIONS[compression], enable_data_crcs=True)
        w.start(profile=lf.PROFILE, library="canopycorr repair")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        topics: dict[int, str] = {}
        known = drive._summary  # a CRC-checked summary defines channels a lost chunk held
        records: Iterable[Any] = drive._stream_records()
        if known is not None:
            records = itertools.chain(known.schemas.values(), known.channels.values(), records)
        for rec in records:
            if isinstance(rec, Schema) and rec.id not in schema_ids:
                schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel) and rec.id not in channel_ids:
                channel_ids[rec.id] = w.register_channel(
                    rec.topic, rec.message_encoding, schema_ids.get(rec.schema_id, 0), rec.metadata
                )
                topics[rec.id] = rec.topic
            elif isinstance(rec, Message) and rec.channel_id in channel_ids:
                w.add_message(
                    channel_ids[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence
                )
                topic = topics[rec.channel_id]
                counts[topic] = counts.get(topic, 0) + 1
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))
        stopped = drive.report.stopped_reason
        if drive.report.damage:
            skipped = "; ".join(d.describe() for d in drive.report.damage)
            stopped += f"; {len(drive.report.damage)} damaged chunk(s)/record(s) skipped: {skipped}"
        w.add_metadata(lf.METADATA_REPAIR, {lf.KEY_REPAIR_SOURCE: src.name, lf.KEY_REPAIR_STOPPED: stopped})
        w.finish()
    return counts


def packet_device_times_ns(scan: lf.VelodyneScanMsg) -> list[int]:
    """Device time (UTC ns) of every packet of a scan: its top-of-hour stamp resolved near the header."""
    return [vlp16_device_time_ns(lf.vlp16_top_of_hour_us(p), scan.stamp_ns) for p in scan.packets]
