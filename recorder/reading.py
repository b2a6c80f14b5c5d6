"""Low-level reading of canopycorr drives, shared by ``info`` and the replay.

A drive closed cleanly has an MCAP summary: it is read with the seeking reader (chunk indexes,
time-range seeks). A drive that lost its summary (``kill -9``, power cut, disk full) is read in
*recover* mode: records are streamed from the start until the file ends (``EndOfFile``), keeping
every complete chunk. Either way messages come out in log-time order with bounded memory: the
seeking reader merges chunks by their time ranges, recover mode sorts within a sliding window.
"""

from __future__ import annotations

import heapq
import io
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from recorder import logformat as lf
from recorder.clock import vlp16_device_time_ns
from recorder.errors import RecorderError
from recorder.writer import COMPRESSIONS

MCAP_MAGIC = b"\x89MCAP0\r\n"


class DriveReadError(RecorderError):
    """A file that cannot be read as a drive (names the file and what is wrong)."""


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


def _cut_off_reason(error: Exception, report: RecoverReport) -> str:
    """Why a streamed read stopped early, naming the offset of the last complete record."""
    kind = "truncated record" if isinstance(error, struct.error) else type(error).__name__
    detail = f" ({error})" if str(error) else ""
    return (
        f"{kind}{detail}: the file ends or breaks after offset {report.bytes_read} "
        f"of {report.bytes_total} bytes (the last complete record)"
    )


def _has_summary(f: IO[bytes]) -> bool:
    try:
        return SeekingReader(f).get_summary() is not None
    except (McapError, struct.error, ValueError, OSError, EOFError):
        return False
    finally:
        f.seek(0, io.SEEK_SET)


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
        self.has_summary = _has_summary(self._file)
        self.recover = (not self.has_summary) if recover is None else recover
        if not self.has_summary and not self.recover:
            self._file.close()
            raise DriveReadError(f"{self.path}: no summary (not closed cleanly); read it in recover mode")
        self._reorder_window_ns = int(reorder_window_s * 1e9)
        self.report = RecoverReport()
        self._seeking = SeekingReader(self._file) if not self.recover else None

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
        """All records from the start until the file ends or a record is cut off."""
        f = open(self.path, "rb")  # noqa: SIM115 - closed below
        try:
            reader = StreamReader(f, emit_chunks=emit_chunks, record_size_limit=1 << 31)
            self.report = RecoverReport(bytes_total=self.path.stat().st_size)
            try:
                for rec in reader.records:
                    self.report.records += 1
                    self.report.bytes_read = f.tell()
                    yield rec
                self.report.stopped_reason = "footer"
            except (McapError, struct.error, EOFError, ValueError) as e:
                self.report.stopped_reason = _cut_off_reason(e, self.report)
        finally:
            f.close()

    # --- summary-level facts -----------------------------------------------------------------------
    def topics(self) -> dict[str, str]:
        """topic -> schema name for every channel in the file."""
        if self._seeking is not None:
            s = self._seeking.get_summary()
            assert s is not None
            return {
                c.topic: (s.schemas[c.schema_id].name if c.schema_id else "") for c in s.channels.values()
            }
        schemas: dict[int, str] = {}
        out: dict[str, str] = {}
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
        for m in records:
            out.setdefault(m.name, {}).update(m.metadata)
        return out

    def message_counts(self) -> dict[str, int]:
        """Messages per topic (from the summary statistics, or counted in recover mode)."""
        if self._seeking is not None:
            s = self._seeking.get_summary()
            assert s is not None and s.statistics is not None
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
            for schema, channel, msg in self._seeking.iter_messages(
                topics=sorted(wanted) if wanted is not None else None,
                starting_at=start_ns,
                ending_before=end_ns,
                log_time_order=True,
            ):
                yield DriveMessage(
                    channel.topic,
                    schema.name if schema is not None else "",
                    msg.log_time,
                    msg.publish_time,
                    msg.sequence,
                    msg.data,
                )
            return
        yield from self._recover_messages(wanted, start_ns, end_ns)

    def _recover_messages(
        self, wanted: set[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[DriveMessage]:
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str]] = {}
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
                topic, schema = channels.get(rec.channel_id, ("", ""))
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
    file order, times untouched) and metadata records are copied. Returns messages per topic.
    """
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise DriveReadError(f"{src}: repair needs a different output file")
    counts: dict[str, int] = {}
    with open_drive(src, recover=True) as drive, open(dst, "wb") as f:
        w = Writer(f, compression=COMPRESSIONS[compression])
        w.start(profile=lf.PROFILE, library="canopycorr repair")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        topics: dict[int, str] = {}
        for rec in drive._stream_records():
            if isinstance(rec, Schema):
                schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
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
        w.add_metadata(
            lf.METADATA_REPAIR,
            {lf.KEY_REPAIR_SOURCE: src.name, lf.KEY_REPAIR_STOPPED: drive.report.stopped_reason},
        )
        w.finish()
    return counts


def packet_device_times_ns(scan: lf.VelodyneScanMsg) -> list[int]:
    """Device time (UTC ns) of every packet of a scan: its top-of-hour stamp resolved near the header."""
    return [vlp16_device_time_ns(lf.vlp16_top_of_hour_us(p), scan.stamp_ns) for p in scan.packets]
