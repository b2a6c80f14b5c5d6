"""A drive's messages, topic by topic: the file record every stream reader takes, and payloads
gathered as byte rows for decoding many at once.

:class:`DriveFile` is what was read once about the file (its path, the read mode and the
CRC-checked summary), so no stream pass opens the file only to parse the summary again. A cleanly
closed file is read through its message indexes (:mod:`replay.indexed`); otherwise through the
recorder's reader (a file without summary needs recover mode).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, TypeVar

import numpy as np
from mcap.summary import Summary
from numpy.typing import NDArray

from recorder import logformat as lf
from recorder.reading import open_drive
from replay.errors import ReplayInputError
from replay.indexed import (
    ChunkRows,
    TopicRows,
    iter_indexed,
    iter_indexed_rows,
    iter_indexed_with_rows,
    read_drive_summary,
)


@dataclass(frozen=True, eq=False)
class DriveFile:
    """A drive file as read once: path, read mode and (plain mode) its CRC-checked summary.

    ``summary`` None in plain mode means the file has no usable summary or indexes: the passes then
    go through the recorder's reader, which says why it cannot read the file.
    """

    path: Path
    recover: bool = False
    summary: Summary | None = None

    @classmethod
    def open(cls, path: str | Path, *, recover: bool = False) -> DriveFile:
        """The record of ``path``: its summary read here, once (none in recover mode)."""
        return cls(Path(path), recover, None if recover else read_drive_summary(path))

    def messages(
        self, topics: list[str], *, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """Messages of ``topics`` with ``start_ns <= log_time < end_ns``, with bounded memory."""
        return iter_messages(self, topics, start_ns=start_ns, end_ns=end_ns)

    def rows(self, topics: list[str]) -> Iterator[ChunkRows] | None:
        """The topics' payloads as byte rows chunk by chunk; None without indexes or in recover mode."""
        if self.recover or self.summary is None:
            return None
        return iter_indexed_rows(self.path, topics, summary=self.summary)

    def messages_and_rows(
        self, topics: list[str], row_topics: list[str], *, ahead_s: float = 0.0
    ) -> Iterator[tuple[str, int, bytes] | ChunkRows] | None:
        """One read of each chunk for both: the messages of ``topics`` and the rows of
        ``row_topics``, these ``ahead_s`` ahead (:func:`replay.indexed.iter_indexed_with_rows`);
        None without indexes or in recover mode."""
        if self.recover or self.summary is None:
            return None
        return iter_indexed_with_rows(self.path, topics, row_topics, ahead_s=ahead_s, summary=self.summary)

    def message_count(self, topic: str) -> int | None:
        """Messages on ``topic`` from the summary statistics (None: no summary or statistics)."""
        if self.recover or self.summary is None or self.summary.statistics is None:
            return None
        by_id = self.summary.statistics.channel_message_counts
        return sum(int(by_id.get(cid, 0)) for cid, ch in self.summary.channels.items() if ch.topic == topic)


DriveLike = DriveFile | str | Path


def drive_file(drive: DriveLike, recover: bool = False) -> DriveFile:
    """A :class:`DriveFile` as it is, or the record of a path (its summary read once, here)."""
    return drive if isinstance(drive, DriveFile) else DriveFile.open(drive, recover=recover)


class RawMessage(NamedTuple):
    """A stored message: topic, MCAP log time (ns, the shared host clock), CDR payload."""

    topic: str
    log_time_ns: int
    data: bytes


def iter_messages(
    drive: DriveLike,
    topics: list[str],
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    recover: bool = False,
) -> Iterator[RawMessage]:
    """Messages of ``topics`` with ``start_ns <= log_time < end_ns``, with bounded memory.

    A cleanly closed file is read through its message indexes (:mod:`replay.indexed`; chunk by
    chunk, which for each topic of a recorder-written file is log-time order); otherwise through
    the recorder's reader. A file without summary needs recover mode (it is refused otherwise,
    naming the file). ``recover`` is used only when ``drive`` is a path.
    """
    f = drive_file(drive, recover)
    fast = None if f.recover or f.summary is None else iter_indexed(f.path, topics, summary=f.summary)
    if fast is not None:
        for topic, t, data in fast:
            if (start_ns is None or t >= start_ns) and (end_ns is None or t < end_ns):
                yield RawMessage(topic, t, data)
        return
    with open_drive(f.path, recover=f.recover) as opened:
        for m in opened.messages(topics, start_ns=start_ns, end_ns=end_ns):
            yield RawMessage(m.topic, m.log_time_ns, m.data)


@dataclass(frozen=True, eq=False)
class Gathered:
    """One topic's payloads in read order: log times, and byte rows grouped by payload length
    (``groups[L] = (positions in read order, rows (n, L))``)."""

    topic: str
    log_time_ns: NDArray[np.int64]
    groups: dict[int, tuple[NDArray[np.int64], NDArray[np.uint8]]]


def gather(drive: DriveFile, topics: list[str]) -> dict[str, Gathered]:
    """Every payload of ``topics`` as byte rows: through the message indexes (no Python object per
    message) when the file has them, else message by message through :func:`iter_messages`."""
    return assemble(chunk_rows(drive, topics), topics)


def assemble(chunks: Iterable[ChunkRows], topics: list[str]) -> dict[str, Gathered]:
    """:func:`gather`'s topics from its chunks' byte rows (a chunk's ``counts`` number every
    message of a topic, also those of groups a caller took out of it first)."""
    base = dict.fromkeys(topics, 0)
    parts: dict[str, dict[int, list[tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.uint8]]]]]
    parts = {t: {} for t in topics}
    for chunk in chunks:
        for g in chunk.groups:
            if g.topic not in parts:
                continue
            parts[g.topic].setdefault(g.rows.shape[1], []).append(
                (base[g.topic] + g.order, g.log_time_ns, g.rows)
            )
        for topic, n in chunk.counts.items():
            if topic in base:
                base[topic] += n
    out = {}
    for topic in topics:
        times = np.zeros(base[topic], dtype=np.int64)
        groups = {}
        for length, pieces in parts[topic].items():
            pos = np.concatenate([p for p, _, _ in pieces])
            times[pos] = np.concatenate([t for _, t, _ in pieces])
            groups[length] = (pos, np.concatenate([r for _, _, r in pieces]))
        out[topic] = Gathered(topic, times, groups)
    return out


#: Messages read one by one (no indexes) go into byte rows this many at a time.
MESSAGE_BATCH = 512


def chunk_rows(drive: DriveFile, topics: list[str]) -> Iterator[ChunkRows]:
    """The topics' payloads as byte rows, a chunk (or, without indexes, a batch of messages read
    one by one) at a time: memory stays bounded whichever way the file is read."""
    rows = drive.rows(topics)
    return rows if rows is not None else _message_rows(drive, topics)


def _message_rows(drive: DriveFile, topics: list[str]) -> Iterator[ChunkRows]:
    batch: list[RawMessage] = []
    for raw in iter_messages(drive, topics):
        batch.append(raw)
        if len(batch) == MESSAGE_BATCH:
            yield _as_rows(batch)
            batch = []
    if batch:
        yield _as_rows(batch)


def _as_rows(batch: list[RawMessage]) -> ChunkRows:
    """A batch of messages as a chunk's rows: per topic and payload length, in read order."""
    counts: dict[str, int] = {}
    keyed: dict[tuple[str, int], list[tuple[int, RawMessage]]] = {}
    for raw in batch:
        rank = counts.get(raw.topic, 0)
        counts[raw.topic] = rank + 1
        keyed.setdefault((raw.topic, len(raw.data)), []).append((rank, raw))
    groups = []
    for (topic, length), items in keyed.items():
        joined = b"".join(raw.data for _, raw in items)
        groups.append(
            TopicRows(
                topic,
                np.array([rank for rank, _ in items], dtype=np.int64),
                np.array([raw.log_time_ns for _, raw in items], dtype=np.int64),
                np.frombuffer(joined, dtype=np.uint8).reshape(len(items), length),
            )
        )
    return ChunkRows(counts, groups)


_Decoded = TypeVar("_Decoded")


def decode_topic(
    path: str | Path,
    gathered: Gathered,
    decode_rows: Callable[[NDArray[np.uint8]], _Decoded],
    columns: Callable[[_Decoded], dict[str, np.ndarray]],
) -> dict[str, np.ndarray]:
    """The topic's columns in read order, each length group decoded at once.

    A message that does not decode is a :class:`ReplayInputError` naming the topic and its log
    time (the first such message in read order).
    """
    out: dict[str, np.ndarray] = {}
    failure: tuple[int, int, lf.LogFormatError] | None = None
    n = gathered.log_time_ns.size
    for pos, rows in gathered.groups.values():
        try:
            cols = columns(decode_rows(rows))
        except lf.BatchDecodeError as exc:
            where = int(pos[exc.index])
            if failure is None or where < failure[0]:
                failure = (where, int(gathered.log_time_ns[where]), exc.error)
            continue
        for key, v in cols.items():
            if key not in out:
                out[key] = np.zeros((n, *v.shape[1:]), dtype=v.dtype)
            out[key][pos] = v
    if failure is not None:
        _, t, err = failure
        raise ReplayInputError(f"{path}: {gathered.topic} at log time {t} ns: {err}") from err
    if not out:  # no messages: empty columns of the right shapes
        cols = columns(decode_rows(np.zeros((0, 0), dtype=np.uint8)))
        out = {key: v[:0] for key, v in cols.items()}
    return out
