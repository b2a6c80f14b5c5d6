"""Read a few topics of a cleanly closed drive through its message indexes.

The recorder interleaves 200 Hz truth poses, 50 Hz INS, 147 Hz position packets and the LiDAR in
shared chunks. A generic MCAP read parses every record of every chunk it touches, so reading the
small INS topics costs as much as reading the whole file. The MCAP message indexes (one per
channel per chunk, written by the recorder) give each message's offset inside the decompressed
chunk: this reader decompresses the chunks that hold the wanted channels and cuts out just those
messages. Files without a summary (or without indexes) go through :mod:`recorder.reading`.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Chunk, ChunkIndex, MessageIndex

_OP_MESSAGE = 0x05
_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_HEAD_AFTER_LENGTH = 2 + 4 + 8 + 8


def iter_indexed(path: str | Path, topics: Iterable[str]) -> Iterator[tuple[str, int, bytes]] | None:
    """(topic, log_time_ns, data) of the topics' messages, chunk by chunk (each chunk in log-time
    order); None when the file has no summary or no message indexes (use the generic reader)."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            summary = SeekingReader(f).get_summary()
    except (McapError, struct.error, ValueError, OSError, EOFError):
        return None
    if summary is None or not summary.chunk_indexes:
        return None
    wanted = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in set(topics)}
    if any(not ci.message_index_offsets and ci.message_index_length for ci in summary.chunk_indexes):
        return None
    return _iter(p, summary.chunk_indexes, wanted)


def _iter(
    path: Path, chunk_indexes: list[ChunkIndex], wanted: dict[int, str]
) -> Iterator[tuple[str, int, bytes]]:
    with path.open("rb") as f:
        for ci in chunk_indexes:
            offsets = {cid: off for cid, off in ci.message_index_offsets.items() if cid in wanted}
            if not offsets:
                continue
            entries: list[tuple[int, int, int]] = []
            for cid, off in offsets.items():
                f.seek(off + 1 + 8)  # skip the MessageIndex record's opcode and length
                index = MessageIndex.read(ReadDataStream(f))
                entries.extend((t, o, cid) for t, o in index.records)
            f.seek(ci.chunk_start_offset + 1 + 8)
            chunk = Chunk.read(ReadDataStream(f))
            data = memoryview(_decompress(chunk, path))
            entries.sort()
            for log_time, offset, cid in entries:
                opcode, length, channel_id, _seq, _log, _pub = _HEAD.unpack_from(data, offset)
                if opcode != _OP_MESSAGE or channel_id != cid:
                    raise McapError(
                        f"{path}: message index of channel {cid} points at offset {offset} wrongly"
                    )
                start = offset + _HEAD.size
                yield wanted[cid], log_time, bytes(data[start : offset + 9 + length])


def _decompress(chunk: Chunk, path: Path) -> bytes:
    if chunk.compression == "zstd":
        import zstandard

        return bytes(zstandard.decompress(chunk.data, chunk.uncompressed_size))
    if chunk.compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(chunk.data))
    if chunk.compression == "":
        return bytes(chunk.data)
    raise McapError(f"{path}: chunk compression {chunk.compression!r} is not supported")
