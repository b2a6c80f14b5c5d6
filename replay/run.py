"""Replay a drive to its outputs (.rrd, results, summary) with a progress bar; and the demo."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import polars as pl
from tqdm import tqdm

from canopycorr.correction import MODEL_NAMES
from recorder.atomic import OutputError, atomic_outputs
from recorder.startup import imports_frozen
from recorder.stopping import STOP
from replay.drive_id import drive_identity
from replay.engine import ReplayConfig, ReplayOutput, TreeOutcome, decode_ahead, default_workers, run_replay
from replay.prescribe import PrescriptionConfig
from replay.prescription_run import PrescriptionFiles, finish_prescriptions, prescription_stage
from replay.prescription_stage import POSE_ARRIVAL, PrescriptionStage
from replay.raw_mode import DEFAULT_RAW
from replay.results import headline, results_table, summarize, write_results, write_summary
from replay.settings import provenance
from replay.source import DriveSource, as_source
from replay.stages import BandStage


@dataclass(frozen=True, eq=False)
class ReplayFiles:
    """What a replay produced and where it went."""

    output: ReplayOutput
    table: pl.DataFrame
    summary: dict[str, Any]
    rrd: Path | None
    results: tuple[Path, Path] | None
    summary_path: Path | None
    prescriptions: PrescriptionFiles | None = None

    def report(self) -> str:
        s = self.output.stats
        lines = [
            f"{s.scans} scans, {s.points} points, INS from {s.ins_source}; "
            f"{s.trees_processed} of {s.trees_found} trees processed, {self.table.height} result rows"
        ]
        lines += [f"  note: {note}" for note in s.time_notes]
        lines += [f"  DAMAGED: {line}" for line in s.damaged]
        lines += [f"  skipped: {reason}" for reason in s.skipped[:10]]
        if len(s.skipped) > 10:
            lines.append(f"  ... {len(s.skipped) - 10} more skipped")
        for name, path in (("recording", self.rrd), ("summary", self.summary_path)):
            if path is not None:
                lines.append(f"{name}: {path}")
        if self.results is not None:
            lines.append(f"results: {self.results[0]} and {self.results[1]}")
        if self.prescriptions is not None:
            lines += self.prescriptions.report()
        if self.table.height:
            lines += headline(self.summary)
        return "\n".join(lines)


def replay_drive(
    drive: Path | DriveSource,
    config: ReplayConfig,
    *,
    rrd: str | Path | None = None,
    spawn: bool = False,
    connect: str | None = None,
    results: str | Path | None = None,
    summary: str | Path | None = None,
    progress: bool = True,
    on_ready: Callable[[], None] | None = None,
    on_recording_end: Callable[[Any, list[TreeOutcome]], None] | None = None,
    raw: str = DEFAULT_RAW,
    prescription: PrescriptionConfig | None = None,
    prescription_out: str | Path | None = None,
    prescription_pose: str = POSE_ARRIVAL,
) -> ReplayFiles:
    """Replay with the Rerun logger when a sink is asked for, then write the tables.

    With ``prescription`` (or ``prescription_out``) the offline prescription twin runs as a
    stage of the replay (:mod:`replay.prescription_stage`): its table goes to
    ``prescription_out``, its spray scores (simulated drives) into the summary's ``spray``;
    ``prescription_pose`` is the pose they are made with (the actual arrival's, or predicted).

    ``on_recording_end(recording, outcomes)`` runs as the recording ends (e.g. its properties).
    ``raw`` is how much of each raw scan the recording holds (:mod:`replay.raw_mode`).

    Every file output is complete or absent: the ``.rrd`` is written under a temporary name and
    renamed once the recording is flushed (:mod:`recorder.atomic`), the tables likewise.
    ``on_ready`` is called once the drive is known to be readable, before the replay starts.
    ``drive`` is a path (opened here, once) or a :class:`~replay.source.DriveSource`.
    """
    source = as_source(drive, recover=config.recover)  # bad input fails before any output
    total = source.lidar_count()
    if on_ready is not None:
        on_ready()
    try:
        decode_ahead(source, config)  # the device times and the first scans, while the recording opens
        stage = None
        if prescription is not None or prescription_out is not None:
            stage = prescription_stage(source, config, prescription, pose=prescription_pose)
        with atomic_outputs(*([rrd] if rrd is not None else []), make_parents=True) as rrd_temps:
            out = _replay_logged(
                source,
                config,
                rrd_temp=rrd_temps[0] if rrd_temps else None,
                rrd=Path(rrd) if rrd is not None else None,
                spawn=spawn,
                connect=connect,
                total=total,
                progress=progress,
                on_recording_end=on_recording_end,
                raw=raw,
                stages=() if stage is None else (stage,),
            )
    finally:
        source.close_ahead()  # a replay that failed before taking it up
    table = results_table(out.outcomes, out.timeline.origin if out.timeline is not None else None)
    record = provenance(config, drive_identity(source.path))
    summ = summarize(table)
    summ.update(record)
    summ["stats"] = {
        "scans": out.stats.scans,
        "points": out.stats.points,
        "trees_found": out.stats.trees_found,
        "trees_processed": out.stats.trees_processed,
        "ins_source": out.stats.ins_source,
        "simulated": out.stats.simulated,
    }
    written = write_results(table, results, record) if results is not None else None
    presc = None if stage is None else finish_prescriptions(stage, summ, prescription_out, record)
    spath = write_summary(summ, summary) if summary is not None else None
    return ReplayFiles(out, table, summ, Path(rrd) if rrd is not None else None, written, spath, presc)


def _replay_logged(
    source: DriveSource,
    config: ReplayConfig,
    *,
    rrd_temp: Path | None,
    rrd: Path | None,
    spawn: bool,
    connect: str | None,
    total: int | None,
    progress: bool,
    on_recording_end: Callable[[Any, list[TreeOutcome]], None] | None = None,
    raw: str = DEFAULT_RAW,
    stages: Sequence[BandStage] = (),
) -> ReplayOutput:
    """The replay with its Rerun sink (to ``rrd_temp``, a viewer, or none) and progress bar; a
    prescription stage's spray maps go to the recording once, at the end."""
    with imports_frozen():  # Rerun's modules, loaded while the decoding process starts
        from replay.rerun_log import RecordingWriteError, RerunLogger, open_recording
        from replay.rerun_prescription import log_prescriptions

    presc = next((s for s in stages if isinstance(s, PrescriptionStage)), None)
    logger = None
    if rrd_temp is not None or spawn or connect is not None:
        logger = RerunLogger(
            open_recording(
                rrd=rrd_temp,
                spawn=spawn,
                connect=connect,
                distances_m=config.distances_m,
                models=config.models,
                prescriptions=presc is not None,
            ),
            on_end=on_recording_end,
            raw=raw,
            file=rrd_temp,
        )
    bar = None
    if progress:
        bar = tqdm(total=total, unit="scan", desc=f"replay {source.path.name}", dynamic_ncols=True)

    def tick(_n: int, _points: int) -> None:
        if bar is not None:
            bar.update(1)

    failed = True
    try:
        out = run_replay(source, config, logger, progress=tick, stages=stages)
        if logger is not None and presc is not None:
            log_prescriptions(logger.rec, presc.block, presc.config, presc.scores())
        failed = False
    except RecordingWriteError as exc:
        raise _not_written(rrd, exc) from None
    finally:
        if bar is not None:
            bar.close()
        if logger is not None:
            with STOP.shielded(str(rrd) if rrd is not None else "the Rerun recording"):
                try:
                    logger.close()
                except RecordingWriteError as exc:
                    if not failed:  # else the replay's own error is the one to report
                        raise _not_written(rrd, exc) from None
    return out


def _not_written(rrd: Path | None, exc: Exception) -> OutputError:
    """The SDK's failure to write the recording (a full disk) as one line naming the file."""
    return OutputError(f"{rrd or 'the Rerun recording'}: not written completely ({exc})")


def per_tree_table(table: pl.DataFrame) -> str:
    """Plain-text table: per tree and distance, for every model the off-target % (against the
    truth where there is one: residual; else the study's figure) and error (m), then the same
    uncorrected."""
    if table.height == 0:
        return "(no trees)"
    models = sorted(table["model"].unique().to_list())
    truth = table["offtarget_residual_pct"].null_count() < table.height
    off = "offtarget_residual_pct" if truth else "offtarget_pct"
    head = f"{'tree':>4} {'dist m':>6} " + " ".join(f"{m + ' off%':>11} {m + ' err m':>11}" for m in models)
    head += f" {'none off%':>10} {'none err m':>10}"
    lines = [head, "-" * len(head)]
    keys = table.select(["tree_id", "distance_m"]).unique().sort(["tree_id", "distance_m"])
    for tree_id, dist in keys.iter_rows():
        sub = table.filter((pl.col("tree_id") == tree_id) & (pl.col("distance_m") == dist))
        cells = []
        for m in models:
            row = sub.filter(pl.col("model") == m)
            if row.height == 0:
                cells.append(f"{'-':>11} {'-':>11}")
                continue
            cells.append(f"{_cell(row[off][0], '.2f'):>11} {_cell(row['error_corrected_m'][0], '.4f'):>11}")
        unc_off, unc_err = sub["offtarget_uncorrected_pct"][0], sub["error_uncorrected_m"][0]
        lines.append(
            f"{tree_id:>4} {dist:>6.2f} "
            + " ".join(cells)
            + f" {_cell(unc_off, '.2f'):>10} {_cell(unc_err, '.4f'):>10}"
        )
    return "\n".join(lines)


def _cell(value: float | None, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def run_demo(out_dir: Path, *, duration_s: float = 20.0, seed: int = 7, site: str = "site3") -> str:
    """Simulate a short drive, replay it with every model, write .rrd/results/summary, return a report."""
    from recorder.sim import SimConfig, write_drive

    out_dir.mkdir(parents=True, exist_ok=True)
    drive = out_dir / f"{site}.mcap"
    print(f"simulating {duration_s:g} s on {site} (seed {seed}) -> {drive}", flush=True)
    write_drive(SimConfig(site=site, duration_s=duration_s, seed=seed), drive, progress=True)
    config = ReplayConfig(models=MODEL_NAMES, workers=default_workers())
    files = replay_drive(
        drive,
        replace(config),
        rrd=out_dir / "replay.rrd",
        results=out_dir / "results.parquet",
        summary=out_dir / "summary.json",
    )
    lines = [files.report(), "", per_tree_table(files.table), ""]
    lines += ["", f"open the recording with:  rerun {out_dir / 'replay.rrd'}"]
    return "\n".join(lines)
