"""One drive of a batch, as its worker runs it: replay (or check) it, write its outputs atomically.

A drive's partition (``results/drive=<name>/part-0.parquet``) and recording (``rrd/<name>.rrd``)
are written under temporary names in their own folders and renamed once both are complete, so a
drive is either wholly written or not at all, and a retried drive replaces its outputs, never adds
to them. A drive that fails (a corrupt or unreadable file) comes back as one error line.

Test hook: with ``CANOPYCORR_BATCH_KILL_ONCE=<drive name>`` in the batch's environment, the first
attempt of that drive kills its own process (``os._exit``) after writing its temporary files and
before renaming them (the marker file ``.killed-once-<name>`` it leaves in the output folder makes
it the first attempt only, and shows it happened): the retry, the temporary-file sweep and the
no-duplicate rows are tested with it.
"""

from __future__ import annotations

import os
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from canopycorr.errors import CanopycorrError
from replay.batch.drives import DriveSpec
from replay.engine import ReplayConfig
from replay.source import DriveSource

KILL_ONCE_ENV = "CANOPYCORR_BATCH_KILL_ONCE"
KILLED_EXIT_CODE = 137
KILL_MARKER = ".killed-once-"
RESULTS_DIR = "results"
RRD_DIR = "rrd"
PART_NAME = "part-0.parquet"
#: Temporary outputs are hidden files with this in their name (swept after an interrupted batch).
TMP_MARK = ".tmp-"


def partition_dir(out_dir: Path, name: str) -> Path:
    return out_dir / RESULTS_DIR / f"drive={name}"


def rrd_path(out_dir: Path, name: str) -> Path:
    return out_dir / RRD_DIR / f"{name}.rrd"


def _tmp(final: Path) -> Path:
    return final.with_name(f".{final.name}{TMP_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}")


def error_line(exc: BaseException) -> str:
    """One line: the toolkit's own errors as they read; anything else with its type."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if isinstance(exc, (ValueError, OSError, CanopycorrError)) and text:
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


@dataclass(frozen=True)
class ReplayTask:
    """A drive to replay into ``out_dir`` with ``config``; ``kill_once``: the test hook above."""

    drive: DriveSpec
    out_dir: Path
    config: ReplayConfig
    kill_once: bool = False


@dataclass(frozen=True)
class CheckTask:
    """A drive to check against (with ``update``, to write) its golden file."""

    drive: DriveSpec
    golden: Path
    update: bool
    config: ReplayConfig | None
    recover: bool
    workers: int


@dataclass(frozen=True)
class DriveOutcome:
    """What one drive's task gives back: its figures, or the one line it failed with."""

    name: str
    path: str
    error: str | None = None
    rows: int = 0
    trees: int = 0
    scans: int = 0
    points: int = 0
    seconds: float = 0.0
    summary: dict[str, Any] = field(default_factory=dict)
    drifts: tuple[Any, ...] = ()  # replay.check.Drift, for checks
    updated: bool = False
    pid: int = 0

    @property
    def ok(self) -> bool:
        return self.error is None


def _kill_if_asked(task: ReplayTask) -> None:
    if not task.kill_once:
        return
    marker = task.out_dir / f"{KILL_MARKER}{task.drive.name}"
    if marker.exists():
        return
    marker.touch()
    os._exit(KILLED_EXIT_CODE)


def _remove(*paths: Path) -> None:
    for p in paths:
        p.unlink(missing_ok=True)


def replay_task(task: ReplayTask) -> DriveOutcome:
    """Replay one drive to its partition and recording (both or neither), or fail as one line."""
    from replay.batch.properties import drive_identity, recording_hook
    from replay.run import replay_drive

    start = time.perf_counter()
    name, path = task.drive.name, task.drive.path
    part = partition_dir(task.out_dir, name) / PART_NAME
    rrd = rrd_path(task.out_dir, name)
    part_tmp, rrd_tmp = _tmp(part), _tmp(rrd)
    try:
        source = DriveSource.open(path, recover=task.config.recover)  # the drive opened once
        identity = drive_identity(name, source)
        part.parent.mkdir(parents=True, exist_ok=True)
        rrd.parent.mkdir(parents=True, exist_ok=True)
        files = replay_drive(
            source,
            task.config,
            rrd=rrd_tmp,
            progress=False,
            on_recording_end=recording_hook(identity, task.config),
        )
        files.table.write_parquet(part_tmp)
        _kill_if_asked(task)
        os.replace(rrd_tmp, rrd)
        os.replace(part_tmp, part)  # last: a partition present means the drive is complete
    except Exception as exc:  # any failure of one drive is its row; the batch goes on
        return DriveOutcome(name, str(path), error=error_line(exc), seconds=time.perf_counter() - start)
    finally:
        _remove(part_tmp, rrd_tmp)
    stats = files.output.stats
    return DriveOutcome(
        name,
        str(path),
        rows=files.table.height,
        trees=stats.trees_processed,
        scans=stats.scans,
        points=stats.points,
        seconds=time.perf_counter() - start,
        summary=files.summary,
        pid=os.getpid(),
    )


def check_task(task: CheckTask) -> DriveOutcome:
    """Check one drive against its golden file (or write it), or fail as one line."""
    from replay.check import check_drive

    start = time.perf_counter()
    name, path = task.drive.name, task.drive.path
    try:
        result = check_drive(
            path,
            task.golden,
            update=task.update,
            config=task.config if task.update else None,
            recover=task.recover,
            workers=task.workers,
        )
    except Exception as exc:
        return DriveOutcome(name, str(path), error=error_line(exc), seconds=time.perf_counter() - start)
    return DriveOutcome(
        name,
        str(path),
        rows=result.rows,
        seconds=time.perf_counter() - start,
        drifts=tuple(result.drifts),
        updated=result.updated,
        pid=os.getpid(),
    )
