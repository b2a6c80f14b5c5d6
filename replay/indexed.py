"""Read a few topics of a cleanly closed drive through its message indexes.

The recorder interleaves 200 Hz truth poses, 50 Hz INS, 147 Hz position packets and the LiDAR in
shared chunks. A generic MCAP read parses every record of every chunk it touches, so reading the
small INS topics costs as much as reading the whole file. The MCAP message indexes (one per
channel per chunk, written by the recorder) give each message's offset inside the decompressed
chunk: this reader decompresses the chunks that hold the wanted channels and cuts out just those
messages. :func:`iter_indexed` yields them one by one; :func:`iter_indexed_rows` hands them on as
byte rows per chunk, topic and payload length, for decoding many at once. Files without a summary
(or without indexes) go through :mod:`recorder.reading`.

Integrity: the summary is used only when its CRC matches (:func:`recorder.reading.read_summary`);
every chunk's CRC is checked after decompressing it; each indexed message must be a message
record of its channel with the log time the index gives, and a whole pass must find as many
messages per channel as the summary statistics count. Anything else is a
:class:`recorder.reading.DamagedDriveError` naming the file and the chunk's offset (``--recover``
skips damaged chunks), never a message read from damaged bytes.
"""

from __future__ import annotations

import os
import struct
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.summary import Summary
from numpy.lib.stride_tricks import as_strided
from numpy.typing import NDArray

from recorder.reading import DamagedDriveError, read_summary
from recorder.salvage import BadRecord, ChunkHead, chunk_data

_DAMAGE = (struct.error, ValueError, KeyError, IndexError, OverflowError, EOFError)

_OP_MESSAGE = 0x05
_OP_CHUNK = 0x06
_OP_MESSAGE_INDEX = 0x07
_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_HEAD_AFTER_LENGTH = 2 + 4 + 8 + 8


def iter_indexed(
    path: str | Path, topics: Iterable[str], *, summary: Summary | None = None
) -> Iterator[tuple[str, int, bytes]] | None:
    """(topic, log_time_ns, data) of the topics' messages, chunk by chunk (each chunk in log-time
    order); None when the file has no summary or no message indexes (use the generic reader).

    ``summary``: the drive's CRC-checked summary when it has been read already (not read again)."""
    found = _indexed_summary(path, topics, summary)
    if found is None:
        return None
    chunk_indexes, wanted, expected = found
    return _iter(Path(path), chunk_indexes, _Tally(Path(path), wanted, expected), wanted)


def _indexed_summary(
    path: str | Path, topics: Iterable[str], summary: Summary | None = None
) -> tuple[list[ChunkIndex], dict[int, str], dict[int, int] | None] | None:
    """The chunk indexes, the wanted channels (id -> topic) and their message counts from the
    statistics, of a file with message indexes; None when it has no summary, no chunk indexes or
    chunks without their message indexes. A damaged summary is a :class:`DamagedDriveError`.
    A ``summary`` already read is used as it is."""
    if summary is None:
        summary = read_drive_summary(path)
    if summary is None or not summary.chunk_indexes:
        return None
    wanted = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in set(topics)}
    if any(not ci.message_index_offsets and ci.message_index_length for ci in summary.chunk_indexes):
        return None
    return summary.chunk_indexes, wanted, _expected_counts(summary, wanted)


def read_drive_summary(path: str | Path) -> Summary | None:
    """The drive's CRC-checked summary; None when it has none or cannot be opened (then the
    generic reader says why). A damaged summary is a :class:`DamagedDriveError`."""
    try:
        with Path(path).open("rb") as f:
            summary, problem = read_summary(f, os.fstat(f.fileno()).st_size)
    except OSError:
        return None
    if problem is not None:
        raise DamagedDriveError(f"{path}: {problem}; use --recover to read it record by record")
    return summary


def _expected_counts(summary: Summary, wanted: dict[int, str]) -> dict[int, int] | None:
    stats = summary.statistics
    if stats is None:
        return None
    return {cid: int(stats.channel_message_counts.get(cid, 0)) for cid in wanted}


def _check_counts(
    path: Path, got: dict[int, int], wanted: dict[int, str], expected: dict[int, int] | None
) -> None:
    """A finished pass must have found every message the statistics count (a damaged message index
    would drop or repeat some)."""
    if expected is None:
        return
    for cid, n in expected.items():
        if got.get(cid, 0) != n:
            raise DamagedDriveError(
                f"{path}: the message indexes of {wanted[cid]} give {got.get(cid, 0)} messages, the "
                f"summary statistics {n} (a damaged index); use --recover to read the chunks themselves"
            )


class _Tally:
    """The messages a pass finds per channel, checked against the statistics at its end."""

    def __init__(self, path: Path, wanted: dict[int, str], expected: dict[int, int] | None) -> None:
        self._path, self._wanted, self._expected = path, wanted, expected
        self._by_topic = {topic: cid for cid, topic in wanted.items()}
        self._got: dict[int, int] = {}

    def message(self, cid: int) -> None:
        self._got[cid] = self._got.get(cid, 0) + 1

    def rows(self, chunk: ChunkRows) -> None:
        for topic, n in chunk.counts.items():
            cid = self._by_topic[topic]
            self._got[cid] = self._got.get(cid, 0) + n

    def check(self) -> None:
        _check_counts(self._path, self._got, self._wanted, self._expected)


def _iter(
    path: Path, chunk_indexes: list[ChunkIndex], tally: _Tally, wanted: dict[int, str]
) -> Iterator[tuple[str, int, bytes]]:
    with path.open("rb") as f:
        for ci in chunk_indexes:
            read = _read_chunk(path, f, ci, wanted, set())
            for topic, t, data, cid in read[1] if read is not None else ():
                tally.message(cid)
                yield topic, t, data
    tally.check()


#: Message tuples of one chunk: topic, log time, payload, channel id.
_Messages = list[tuple[str, int, bytes, int]]


def _read_chunk(
    path: Path, f: BinaryIO, ci: ChunkIndex, wanted: dict[int, str], as_rows: set[int]
) -> tuple[ChunkRows | None, _Messages] | None:
    """One chunk's messages of the wanted channels in (log time, offset) order, and those of the
    channels in ``as_rows`` as one :class:`ChunkRows` instead (None: it holds none of them); None
    when the chunk holds no wanted channel."""
    offsets = {cid: off for cid, off in ci.message_index_offsets.items() if cid in wanted}
    if not offsets:
        return None
    at = ci.chunk_start_offset
    try:
        entries: list[tuple[int, int, int]] = []
        row_indexes: dict[int, NDArray[np.void]] = {}
        for cid, off in offsets.items():
            f.seek(off + 1 + 8)  # skip the MessageIndex record's opcode and length
            index = MessageIndex.read(ReadDataStream(f))
            if cid in as_rows:
                row_indexes[cid] = np.array(index.records, dtype=_INDEX_ENTRY).reshape(-1)
            else:
                entries.extend((t, o, cid) for t, o in index.records)
        f.seek(at + 1 + 8)
        chunk = Chunk.read(ReadDataStream(f))
        raw = _decompress(chunk, path, at)
        rows = None
        if row_indexes:
            rows = _chunk_rows(path, raw, row_indexes, {cid: wanted[cid] for cid in row_indexes}, at)
        data = memoryview(raw)
        entries.sort()
        out: _Messages = []
        for log_time, offset, cid in entries:
            opcode, length, channel_id, _seq, log, _pub = _HEAD.unpack_from(data, offset)
            end = offset + 9 + length
            if opcode != _OP_MESSAGE or channel_id != cid or log != log_time or end > len(data):
                raise DamagedDriveError(
                    f"{path}: message index of channel {cid} points at offset {offset} wrongly "
                    f"(chunk at offset {at}); use --recover to read the chunks themselves"
                )
            out.append((wanted[cid], log_time, bytes(data[offset + _HEAD.size : end]), cid))
    except DamagedDriveError:
        raise
    except _DAMAGE as exc:
        raise DamagedDriveError(
            f"{path}: chunk at offset {at} or its message indexes are damaged "
            f"({type(exc).__name__}: {exc}); use --recover to skip it"
        ) from None
    return rows, out


#: At most this many chunks are held read ahead for their rows (about 1 MB of messages each).
MAX_CHUNKS_AHEAD = 64


def _iter_rows_ahead(
    path: Path,
    chunk_indexes: list[ChunkIndex],
    tally: _Tally,
    wanted: dict[int, str],
    as_rows: set[int],
    ahead_ns: int,
) -> Iterator[tuple[str, int, bytes] | ChunkRows]:
    """Each chunk's rows as soon as it is read; its messages once the chunks read after it reach
    ``ahead_ns`` of log time past its end (or :data:`MAX_CHUNKS_AHEAD` chunks are held)."""
    held: deque[tuple[int, _Messages]] = deque()  # (last log time, messages) of each chunk held

    def release(out: _Messages) -> Iterator[tuple[str, int, bytes]]:
        for topic, t, data, cid in out:
            tally.message(cid)
            yield topic, t, data

    with path.open("rb") as f:
        for ci in chunk_indexes:
            read = _read_chunk(path, f, ci, wanted, as_rows)
            if read is None:
                continue
            if read[0] is not None:
                tally.rows(read[0])
                yield read[0]
            held.append((ci.message_end_time, read[1]))
            while held and (ci.message_start_time - held[0][0] >= ahead_ns or len(held) > MAX_CHUNKS_AHEAD):
                yield from release(held.popleft()[1])
        for _, out in held:
            yield from release(out)
    tally.check()


def iter_indexed_with_rows(
    path: str | Path,
    topics: Iterable[str],
    row_topics: Iterable[str],
    *,
    ahead_s: float = 0.0,
    summary: Summary | None = None,
) -> Iterator[tuple[str, int, bytes] | ChunkRows] | None:
    """:func:`iter_indexed` of ``topics`` and, from the same decompressed chunks, the
    ``row_topics`` as :func:`iter_indexed_rows` gives them. One read of each chunk serves both, so
    a reader of the big topic hands on a small one without decompressing the file twice. A
    chunk's rows come as soon as it is read, ``ahead_s`` seconds of log time (at least) before
    the messages read with them: so a reader that needs the small topic ahead of the big one has
    it (its messages held meanwhile, a chunk's worth each). The same checks; None when the file
    has no summary or no message indexes."""
    messages, rows = list(topics), list(row_topics)
    found = _indexed_summary(path, [*messages, *rows], summary)
    if found is None:
        return None
    chunk_indexes, wanted, expected = found
    as_rows = {cid for cid, topic in wanted.items() if topic in set(rows)}
    tally = _Tally(Path(path), wanted, expected)
    return _iter_rows_ahead(Path(path), chunk_indexes, tally, wanted, as_rows, round(ahead_s * 1e9))


@dataclass(frozen=True, eq=False)
class TopicRows:
    """Payloads of one topic in one chunk that share a length: rows of an (N, L) uint8 array.

    ``order`` is each row's rank among the topic's messages of the chunk (log-time order, as
    :func:`iter_indexed` yields them), ``log_time_ns`` its MCAP log time.
    """

    topic: str
    order: NDArray[np.int64]
    log_time_ns: NDArray[np.int64]
    rows: NDArray[np.uint8]


@dataclass(frozen=True, eq=False)
class ChunkRows:
    """The wanted messages of one chunk, grouped per topic and payload length."""

    counts: dict[str, int]
    groups: list[TopicRows]


_CHUNK_HEAD = struct.Struct("<BQQQQII")  # opcode, length, start, end, uncompressed size, crc, name length
_U64 = struct.Struct("<Q")
_INDEX_HEAD = struct.Struct("<BQHI")  # MessageIndex: opcode, record length, channel id, records length
_INDEX_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])
_HEAD_DTYPE = np.dtype(
    [
        ("opcode", "u1"),
        ("length", "<u8"),
        ("channel", "<u2"),
        ("sequence", "<u4"),
        ("log", "<u8"),
        ("pub", "<u8"),
    ]
)


def iter_indexed_rows(
    path: str | Path, topics: Iterable[str], *, threads: int | None = None, summary: Summary | None = None
) -> Iterator[ChunkRows] | None:
    """The topics' payloads chunk by chunk as byte rows, for decoding many messages at once.

    The same messages, order and checks as :func:`iter_indexed`, without a Python object per
    message: message indexes and record headers are read with numpy, and chunks are decompressed
    in ``threads`` background threads (default: up to 2 cores) a few chunks ahead, so memory stays
    bounded. None when the file has no summary or no message indexes (or indexes that are not
    right after their chunk). ``summary`` as for :func:`iter_indexed`.
    """
    found = _indexed_summary(path, topics, summary)
    if found is None:
        return None
    chunk_indexes, wanted, expected = found
    if not all(_index_after_chunk(ci) for ci in chunk_indexes):
        return None
    n_threads = max(1, min(2, os.cpu_count() or 1)) if threads is None else max(1, threads)
    rows = _iter_rows(Path(path), chunk_indexes, wanted, n_threads)
    return _rows_counted(Path(path), rows, wanted, expected)


def _rows_counted(
    path: Path, chunks: Iterator[ChunkRows], wanted: dict[int, str], expected: dict[int, int] | None
) -> Iterator[ChunkRows]:
    tally = _Tally(path, wanted, expected)
    for chunk in chunks:
        tally.rows(chunk)
        yield chunk
    tally.check()


def _index_after_chunk(ci: ChunkIndex) -> bool:
    """Whether the chunk's message indexes lie right after it, as the MCAP specification puts them
    (then one read gets the chunk and its indexes)."""
    end = ci.chunk_start_offset + ci.chunk_length
    return all(end <= off < end + ci.message_index_length for off in ci.message_index_offsets.values())


def _parse_index(blob: memoryview, at: int, cid: int, offset: int, path: Path) -> NDArray[np.void]:
    """The (log time, offset) entries of the MessageIndex record at ``blob[at:]`` (file ``offset``)."""
    if at < 0 or at + _INDEX_HEAD.size > len(blob):
        raise DamagedDriveError(f"{path}: message index of channel {cid} at offset {offset} is truncated")
    opcode, _length, channel, n_bytes = _INDEX_HEAD.unpack_from(blob, at)
    body = blob[at + _INDEX_HEAD.size : at + _INDEX_HEAD.size + n_bytes]
    if (
        opcode != _OP_MESSAGE_INDEX
        or channel != cid
        or len(body) != n_bytes
        or n_bytes % _INDEX_ENTRY.itemsize
    ):
        raise DamagedDriveError(f"{path}: message index of channel {cid} at offset {offset} is not one")
    return np.frombuffer(bytes(body), dtype=_INDEX_ENTRY)  # a copy: no view of the file kept


def _iter_rows(
    path: Path, chunk_indexes: list[ChunkIndex], wanted: dict[int, str], threads: int
) -> Iterator[ChunkRows]:
    """Chunks parsed, decompressed and cut into rows in the pool, handed on in chunk order.

    Each thread reads its chunk with one positional read (``os.pread``), so the threads share one
    file descriptor and only the chunks in flight are in memory; a memory map of the whole file
    would count every page it touched as this process's memory, growing with the file.
    """
    pending: deque[Future[ChunkRows]] = deque()
    fd = os.open(path, os.O_RDONLY)
    try:
        with ThreadPoolExecutor(threads, thread_name_prefix="mcap-chunk") as pool:
            for ci in chunk_indexes:
                offsets = {cid: off for cid, off in ci.message_index_offsets.items() if cid in wanted}
                if not offsets:
                    continue
                pending.append(pool.submit(_load_rows, path, fd, ci, offsets, wanted))
                if len(pending) > threads:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
    finally:
        os.close(fd)  # after the pool has finished every read in flight


def _load_rows(
    path: Path,
    fd: int,
    ci: ChunkIndex,
    offsets: dict[int, int],
    wanted: dict[int, str],
) -> ChunkRows:
    start = ci.chunk_start_offset
    try:
        view = memoryview(os.pread(fd, ci.chunk_length + ci.message_index_length, start))
        if len(view) < ci.chunk_length:
            raise DamagedDriveError(f"{path}: chunk at offset {start} runs past the end of the file")
        head, records = _chunk_records(view, ci, path)
        indexes = {cid: _parse_index(view, off - start, cid, off, path) for cid, off in offsets.items()}
        return _chunk_rows(path, _checked(head, records, path, start), indexes, wanted, start)
    except DamagedDriveError:
        raise
    except (*_DAMAGE, MemoryError) as exc:
        raise DamagedDriveError(
            f"{path}: chunk at offset {start} or its message indexes are damaged "
            f"({type(exc).__name__}: {exc}); use --recover to skip it"
        ) from None


def _chunk_records(view: memoryview, ci: ChunkIndex, path: Path) -> tuple[ChunkHead, memoryview]:
    """(fields, compressed records) of the Chunk record at ``view[0:]``, without copying the
    records (the fields as the MCAP specification lays them out)."""
    try:
        opcode, _length, t0, t1, size, crc, n_name = _CHUNK_HEAD.unpack_from(view, 0)
        compression = bytes(view[_CHUNK_HEAD.size : _CHUNK_HEAD.size + n_name]).decode()
        at = _CHUNK_HEAD.size + n_name
        (n_records,) = _U64.unpack_from(view, at)
    except (struct.error, UnicodeDecodeError) as exc:
        at = ci.chunk_start_offset
        raise DamagedDriveError(f"{path}: chunk at offset {at} is truncated ({exc})") from exc
    records = view[at + 8 : at + 8 + n_records]
    if opcode != _OP_CHUNK or len(records) != n_records or at + 8 + n_records > ci.chunk_length:
        raise DamagedDriveError(
            f"{path}: no chunk record of {ci.chunk_length} bytes at offset {ci.chunk_start_offset}"
        )
    return ChunkHead(t0, t1, size, crc, compression, at + 8, n_records), records


def _chunk_rows(
    path: Path, raw: bytes, indexes: dict[int, NDArray[np.void]], wanted: dict[int, str], at: int
) -> ChunkRows:
    data = np.frombuffer(raw, dtype=np.uint8)
    counts: dict[str, int] = {}
    groups: list[TopicRows] = []
    for cid, index in indexes.items():
        order = np.lexsort((index["offset"], index["log_time"]))  # as _iter: (log time, offset)
        log_time = index["log_time"][order].astype(np.int64)
        offset = index["offset"][order].astype(np.int64)
        topic = wanted[cid]
        counts[topic] = int(offset.size)
        if offset.size == 0:
            continue
        bad = (offset < 0) | (offset + _HEAD.size > data.size)
        if bad.any():
            raise DamagedDriveError(
                f"{path}: message index of channel {cid} points at offset {int(offset[bad][0])} wrongly"
            )
        head = _rows_at(data, offset, _HEAD.size).view(_HEAD_DTYPE)[:, 0]
        bad = (head["opcode"] != _OP_MESSAGE) | (head["channel"] != cid)
        bad |= head["log"].astype(np.int64) != log_time
        length = head["length"].astype(np.int64) - _HEAD_AFTER_LENGTH
        bad |= (length < 0) | (offset + _HEAD.size + length > data.size)
        if bad.any():
            raise DamagedDriveError(
                f"{path}: message index of channel {cid} points at offset {int(offset[bad][0])} wrongly "
                f"(chunk at offset {at}); use --recover to read the chunks themselves"
            )
        start = offset + _HEAD.size
        rank = np.arange(offset.size, dtype=np.int64)
        if length[0] == length.max() == length.min():  # the usual case: one length for the topic
            n = int(length[0])
            groups.append(TopicRows(topic, rank, log_time, _rows_at(data, start, n)))
            continue
        for n in np.unique(length).tolist():
            sel = np.flatnonzero(length == n)
            rows = _rows_at(data, start[sel], n)
            groups.append(TopicRows(topic, rank[sel], log_time[sel], rows))
    return ChunkRows(counts, groups)


def _rows_at(data: NDArray[np.uint8], starts: NDArray[np.int64], width: int) -> NDArray[np.uint8]:
    """``data[s : s + width]`` for every start as rows of a new (N, width) array (callers have
    checked the bounds): one row copy each through a strided window view, no index arrays."""
    windows = as_strided(data, shape=(data.size - width + 1, width), strides=(1, 1), writeable=False)
    return windows[starts]


def _decompress(chunk: Chunk, path: Path, at: int) -> bytes:
    head = ChunkHead(
        chunk.message_start_time,
        chunk.message_end_time,
        chunk.uncompressed_size,
        chunk.uncompressed_crc,
        chunk.compression,
        0,
        len(chunk.data),
    )
    return _checked(head, chunk.data, path, at)


def _checked(head: ChunkHead, data: bytes | memoryview, path: Path, at: int) -> bytes:
    """The chunk's decompressed records, their size and CRC checked (:mod:`recorder.salvage`)."""
    try:
        return chunk_data(head, data)
    except BadRecord as bad:
        raise DamagedDriveError(
            f"{path}: chunk at offset {at} is damaged ({bad.reason}); use --recover to skip it"
        ) from None
