"""Recording properties of a drive's ``.rrd``: what drive it is and its headline numbers.

A folder of these recordings opens as one catalog (``rerun server -d DIR``), where the properties
are the columns that tell the drives apart: name, site, date, digest of the file, the replay's
models and distances, trees, mean off-target and error per model.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from recorder import logformat as lf
from replay.engine import ReplayConfig, TreeOutcome
from replay.source import DriveSource

_DIGEST_BLOCK = 1 << 20


@dataclass(frozen=True)
class DriveIdentity:
    """Who a drive is: its batch name, site, recording date (UTC), file digest and size."""

    name: str
    file: str
    site: str
    date: str
    created_utc: str
    sha256: str
    size_bytes: int


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file, read in 1 MiB blocks (a 10-minute drive: well under a second)."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        while block := f.read(_DIGEST_BLOCK):
            h.update(block)
    return h.hexdigest()


def drive_identity(name: str, source: DriveSource) -> DriveIdentity:
    """Site and creation time from the drive's metadata (empty when the recorder wrote none),
    as the source read it when it opened the drive."""
    path = source.path
    info = source.info
    created = info.metadata.get(lf.METADATA_RECORDING, {}).get(lf.KEY_CREATED_UTC, "")
    return DriveIdentity(
        name=name,
        file=path.name,
        site=info.site or "",
        date=created[:10],
        created_utc=created,
        sha256=file_sha256(path),
        size_bytes=path.stat().st_size,
    )


def headline(outcomes: list[TreeOutcome]) -> dict[str, float | int]:
    """Trees, rows, and per model the mean off-target % and mean errors (NaN where no truth)."""
    from replay.results import results_table

    table = results_table(outcomes)
    out: dict[str, float | int] = {"trees": table["tree_id"].n_unique(), "rows": table.height}
    for model in sorted(table["model"].unique().to_list()):
        sub = table.filter(table["model"] == model)
        for col, key in (
            ("offtarget_pct", "mean_offtarget_pct"),
            ("error_corrected_m", "mean_error_corrected_m"),
            ("error_uncorrected_m", "mean_error_uncorrected_m"),
        ):
            values = sub[col].drop_nulls()
            mean = values.mean() if values.len() else None
            out[f"{model}_{key}"] = math.nan if mean is None else float(mean)  # type: ignore[arg-type]
    return out


def _start_time_ns(created_utc: str) -> int | None:
    try:
        stamp = dt.datetime.fromisoformat(created_utc)
    except ValueError:
        return None
    if stamp.tzinfo is None:
        stamp = stamp.replace(tzinfo=dt.UTC)
    return round(stamp.timestamp() * 1e9)


def recording_hook(identity: DriveIdentity, config: ReplayConfig) -> Callable[[Any, list[TreeOutcome]], None]:
    """What the Rerun logger calls at the end of the replay: name and properties of the recording."""

    def send(rec: Any, outcomes: list[TreeOutcome]) -> None:
        import rerun as rr

        rec.send_recording_name(identity.name)
        if (start := _start_time_ns(identity.created_utc)) is not None:
            rec.send_recording_start_time_nanos(start)
        rec.send_property(
            "drive",
            rr.AnyValues(
                name=identity.name,
                file=identity.file,
                site=identity.site,
                date=identity.date,
                sha256=identity.sha256,
                size_bytes=identity.size_bytes,
            ),
        )
        rec.send_property(
            "replay",
            rr.AnyValues(
                models=list(config.models),
                distances_m=list(config.distances_m),
                deskew=config.deskew,
                boundary_thin_m=math.nan if config.boundary_thin_m is None else config.boundary_thin_m,
            ),
        )
        figures: dict[str, Any] = dict(headline(outcomes))
        rec.send_property("results", rr.AnyValues(**figures))

    return send
