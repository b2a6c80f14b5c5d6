"""A drive's identity: which MCAP drive a results table, summary or golden file was made from.

The digest is SHA-256 over a canonical JSON of the file's MCAP summary: every schema (name,
encoding, a digest of its text), every channel (topic, encoding, schema, metadata), the
statistics (message count per topic, first and last log time to the nanosecond, counts of
metadata records and attachments) and every metadata record the summary indexes (the recorder's
and simulator's: source, site, seed, configuration, clock offsets, message counts at close). It
names what a drive holds, not how the writer cut it into chunks (chunks close on a wall-clock
interval, so the same simulated drive written twice can differ in its chunk layout and its size,
never in this digest), at the cost of reading the summary section and the metadata records. A
file with no summary (one that lost it; ``--recover``) is hashed
whole, and says so.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader

from replay.errors import ReplayError

_READ_BLOCK = 1 << 20


class DriveIdentityError(ReplayError):
    """A drive whose identity cannot be read (unreadable file)."""


def drive_identity(path: str | Path) -> dict[str, Any]:
    """``{"file", "size_bytes", "sha256", "digest_of"}`` of an MCAP drive (module docstring)."""
    p = Path(path)
    try:
        size = p.stat().st_size
        with p.open("rb") as f:
            record = _summary_record(f)
            if record is not None:
                digest, what = hashlib.sha256(record), "summary: schemas, channels, message statistics"
            else:
                f.seek(0)
                digest, what = hashlib.sha256(), "whole file (no summary section)"
                while block := f.read(_READ_BLOCK):
                    digest.update(block)
    except OSError as exc:
        reason = exc.strerror or exc
        raise DriveIdentityError(f"{p}: cannot read the drive to identify it ({reason})") from None
    return {"file": p.name, "size_bytes": size, "sha256": digest.hexdigest(), "digest_of": what}


def _summary_record(f: Any) -> bytes | None:
    """The canonical JSON the digest is taken of; None when the file has no usable summary."""
    try:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()} if summary else {}
    except (McapError, ValueError, EOFError, OSError, KeyError):
        return None
    if summary is None or summary.statistics is None:
        return None
    stats = summary.statistics
    schemas = {
        sid: {"name": s.name, "encoding": s.encoding, "sha256": hashlib.sha256(s.data).hexdigest()}
        for sid, s in summary.schemas.items()
    }
    channels = sorted(
        (
            {
                "topic": c.topic,
                "encoding": c.message_encoding,
                "schema": schemas.get(c.schema_id),
                "metadata": dict(c.metadata),
                "messages": stats.channel_message_counts.get(cid, 0),
            }
            for cid, c in summary.channels.items()
        ),
        key=lambda c: (c["topic"], json.dumps(c, sort_keys=True)),
    )
    record = {
        "channels": channels,
        "message_count": stats.message_count,
        "message_start_time_ns": stats.message_start_time,
        "message_end_time_ns": stats.message_end_time,
        "metadata_count": stats.metadata_count,
        "attachment_count": stats.attachment_count,
        "metadata": metadata,
    }
    return json.dumps(record, sort_keys=True, separators=(",", ":")).encode()


def same_drive(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two identities name the same drive (the digest; file name and size may differ)."""
    return a.get("sha256") == b.get("sha256")
