"""Batch replays and checks over many drives, on the ``local`` or the ``ray`` engine.

:func:`batch_replay` writes under one folder: ``results/drive=<name>/part-0.parquet`` (hive
partitions: ``polars.scan_parquet(DIR/"results", hive_partitioning=True)`` reads them as one
table), ``rrd/<name>.rrd`` (with recording properties), ``summary.json`` and ``summary.parquet``
(per drive and over all drives, per model and distance), ``failures.csv`` (one row per failed
drive). :func:`batch_check` checks every drive against ``G/<name>.json``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import polars as pl

from replay.batch.drives import DriveSpec, find_drives
from replay.batch.errors import BatchError
from replay.batch.outputs import (
    drift_table,
    failures_table,
    read_results,
    remove_outputs,
    summary_document,
    summary_table,
    sweep_temporaries,
    write_atomic,
    write_json,
)
from replay.batch.progress import BatchProgress
from replay.batch.task import (
    KILL_ONCE_ENV,
    PART_NAME,
    RESULTS_DIR,
    CheckTask,
    DriveOutcome,
    ReplayTask,
    check_task,
    replay_task,
)
from replay.engine import ReplayConfig

T = TypeVar("T")
ENGINES = ("local", "ray")
DEFAULT_RETRIES = 2


@dataclass(frozen=True)
class BatchSettings:
    """How to run a batch: engine, cluster address, parallel drives, retries, progress line."""

    engine: str = "local"
    address: str | None = None
    jobs: int | None = None
    retries: int = DEFAULT_RETRIES
    progress: bool = True

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise BatchError(f"--engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if self.address is not None and self.engine != "ray":
            raise BatchError("--address joins a Ray cluster: it needs --engine ray")
        if self.jobs is not None and self.jobs < 1:
            raise BatchError(f"--jobs must be at least 1, got {self.jobs}")
        if self.retries < 0:
            raise BatchError(f"--retries must be >= 0, got {self.retries}")


def cores_per_drive(config: ReplayConfig) -> int:
    """A drive's main process and its tree workers, one core each."""
    return config.workers + 1


def _run(
    fn: Callable[[T], DriveOutcome],
    tasks: Sequence[T],
    drives: Sequence[DriveSpec],
    settings: BatchSettings,
    cores: int,
    desc: str,
) -> tuple[list[DriveOutcome], tuple[str, ...], bool]:
    """Every task on the engine: the outcomes in the drives' order, the drives left unfinished,
    whether Ctrl-C stopped it."""
    names = [d.name for d in drives]
    sizes = {d.name: d.size_bytes for d in drives}
    outcomes: dict[str, DriveOutcome] = {}
    bar = BatchProgress(len(drives), sum(sizes.values()), enabled=settings.progress, desc=desc)

    def on_done(outcome: DriveOutcome) -> None:
        outcomes[outcome.name] = outcome
        bar.done(outcome, sizes[outcome.name])

    jobs = settings.jobs
    if jobs is None and settings.engine == "local":
        jobs = max(1, (os.cpu_count() or 1) // cores)
    interrupted = False
    try:
        if settings.engine == "local":
            from replay.batch.local import run_local

            run_local(fn, tasks, names, jobs=jobs or 1, retries=settings.retries, on_done=on_done)
        else:
            from replay.batch.ray_engine import ray_session, run_ray

            num_cpus = None if jobs is None else jobs * cores
            if num_cpus is not None or settings.address is None:
                num_cpus = max(num_cpus or os.cpu_count() or 1, cores)
            with ray_session(settings.address, num_cpus=num_cpus) as ray:
                run_ray(
                    ray, fn, tasks, names, cores_per_drive=cores, retries=settings.retries, on_done=on_done
                )
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    unfinished = tuple(n for n in names if n not in outcomes)
    return [outcomes[n] for n in names if n in outcomes], unfinished, interrupted


@dataclass(frozen=True)
class BatchReport:
    """What a batch did: every finished drive's outcome, where the tables went, and whether it
    was interrupted (and which drives it did not finish)."""

    out_dir: Path
    outcomes: tuple[DriveOutcome, ...]
    unfinished: tuple[str, ...]
    interrupted: bool
    files: tuple[Path, ...]
    other_partitions: tuple[str, ...] = ()
    drifts: pl.DataFrame | None = None

    @property
    def failed(self) -> tuple[DriveOutcome, ...]:
        return tuple(o for o in self.outcomes if not o.ok)

    def text(self) -> str:
        ok = [o for o in self.outcomes if o.ok]
        lines = [
            f"{len(ok)} drive(s) done, {len(self.failed)} failed"
            + (f", {len(self.unfinished)} not run (interrupted)" if self.interrupted else "")
            + f"; {sum(o.trees for o in ok)} trees, {sum(o.rows for o in ok)} result rows"
        ]
        lines += [f"  failed: {o.name}: {o.error}" for o in self.failed]
        if self.other_partitions:
            lines.append(
                f"  note: {self.out_dir / RESULTS_DIR} also holds {len(self.other_partitions)} partition(s) "
                f"of drives not in this batch: {', '.join(self.other_partitions[:5])}"
            )
        lines += [f"wrote {p}" for p in self.files]
        return "\n".join(lines)


def _settings_json(config: ReplayConfig, settings: BatchSettings, n: int) -> dict[str, Any]:
    from replay.check import config_to_json

    return {
        "drives_total": n,
        "engine": settings.engine,
        "jobs": settings.jobs,
        "workers_per_drive": config.workers,
        "replay": config_to_json(config),
    }


def batch_replay(
    patterns: Sequence[str], out_dir: Path, config: ReplayConfig, settings: BatchSettings
) -> BatchReport:
    """Replay every drive the patterns name into ``out_dir``; a failed drive is a row, not an end."""
    drives = find_drives(patterns)
    out_dir.mkdir(parents=True, exist_ok=True)
    kill = os.environ.get(KILL_ONCE_ENV)
    tasks = [ReplayTask(d, out_dir, config, kill_once=d.name == kill) for d in drives]
    try:
        outcomes, unfinished, interrupted = _run(
            replay_task, tasks, drives, settings, cores_per_drive(config), "replay"
        )
    finally:
        sweep_temporaries(out_dir)
    for o in outcomes:
        if not o.ok:  # what an earlier batch wrote for it would contradict its failure row
            remove_outputs(out_dir, o.name)
    names = [o.name for o in outcomes if o.ok]
    table = read_results(out_dir, names)
    summary = summary_table(table)
    doc = summary_document(
        summary, outcomes, settings=_settings_json(config, settings, len(drives)), interrupted=interrupted
    )
    files = (
        write_json(doc, out_dir / "summary.json"),
        write_atomic(out_dir / "summary.parquet", summary.write_parquet),
        write_atomic(out_dir / "failures.csv", failures_table(outcomes).write_csv),
    )
    batch = {d.name for d in drives}
    others = sorted(
        p.parent.name.removeprefix("drive=")
        for p in (out_dir / RESULTS_DIR).glob(f"drive=*/{PART_NAME}")
        if p.parent.name.removeprefix("drive=") not in batch
    )
    return BatchReport(out_dir, tuple(outcomes), unfinished, interrupted, files, tuple(others))


def batch_check(
    patterns: Sequence[str],
    golden_dir: Path,
    *,
    update: bool,
    config: ReplayConfig,
    recover: bool,
    settings: BatchSettings,
    out_dir: Path | None = None,
) -> BatchReport:
    """Check every drive against ``golden_dir/<name>.json`` (``update``: write them; a new golden
    takes ``config``'s settings, an existing one keeps its own). A missing golden is a failure row."""
    drives = find_drives(patterns)
    tasks = []
    for d in drives:
        golden = golden_dir / f"{d.name}.json"
        fresh = update and not golden.exists()
        tasks.append(CheckTask(d, golden, update, config if fresh else None, recover, config.workers))
    outcomes, unfinished, interrupted = _run(
        check_task, tasks, drives, settings, cores_per_drive(config), "check"
    )
    drifts = drift_table(outcomes)
    files: tuple[Path, ...] = ()
    if out_dir is not None:
        files = (
            write_atomic(out_dir / "drifts.csv", drifts.write_csv),
            write_atomic(out_dir / "failures.csv", failures_table(outcomes).write_csv),
        )
    return BatchReport(golden_dir, tuple(outcomes), unfinished, interrupted, files, drifts=drifts)
