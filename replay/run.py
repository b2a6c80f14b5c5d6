"""Replay a drive to its outputs (.rrd, results, summary) with a progress bar; and the demo."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import polars as pl
from tqdm import tqdm

from replay.engine import ReplayConfig, ReplayOutput, TreeOutcome, default_workers, run_replay
from replay.reader import lidar_message_count
from replay.results import results_table, summarize, write_results, write_summary


@dataclass(frozen=True, eq=False)
class ReplayFiles:
    """What a replay produced and where it went."""

    output: ReplayOutput
    table: pl.DataFrame
    summary: dict[str, Any]
    rrd: Path | None
    results: tuple[Path, Path] | None
    summary_path: Path | None

    def report(self) -> str:
        s = self.output.stats
        lines = [
            f"{s.scans} scans, {s.points} points, INS from {s.ins_source}; "
            f"{s.trees_processed} of {s.trees_found} trees processed, {self.table.height} result rows"
        ]
        lines += [f"  skipped: {reason}" for reason in s.skipped[:10]]
        if len(s.skipped) > 10:
            lines.append(f"  ... {len(s.skipped) - 10} more skipped")
        for name, path in (("recording", self.rrd), ("summary", self.summary_path)):
            if path is not None:
                lines.append(f"{name}: {path}")
        if self.results is not None:
            lines.append(f"results: {self.results[0]} and {self.results[1]}")
        return "\n".join(lines)


def replay_drive(
    drive: Path,
    config: ReplayConfig,
    *,
    rrd: str | Path | None = None,
    spawn: bool = False,
    connect: str | None = None,
    results: str | Path | None = None,
    summary: str | Path | None = None,
    progress: bool = True,
    on_recording_end: Callable[[Any, list[TreeOutcome]], None] | None = None,
) -> ReplayFiles:
    """Replay with the Rerun logger when a sink is asked for, then write the tables.

    ``on_recording_end(recording, outcomes)`` runs as the recording ends (e.g. its properties)."""
    from replay.rerun_log import RerunLogger, open_recording

    total = lidar_message_count(drive, recover=config.recover)  # bad input fails before any output
    logger = None
    if rrd is not None or spawn or connect is not None:
        logger = RerunLogger(
            open_recording(rrd=rrd, spawn=spawn, connect=connect, distances_m=config.distances_m),
            on_end=on_recording_end,
        )
    bar = None
    if progress:
        bar = tqdm(total=total, unit="scan", desc=f"replay {drive.name}", dynamic_ncols=True)

    def tick(_n: int, _points: int) -> None:
        if bar is not None:
            bar.update(1)

    try:
        out = run_replay(drive, config, logger, progress=tick)
    finally:
        if bar is not None:
            bar.close()
        if logger is not None:
            logger.close()
    table = results_table(out.outcomes)
    summ = summarize(table)
    summ["drive"] = drive.name
    summ["stats"] = {
        "scans": out.stats.scans,
        "points": out.stats.points,
        "trees_found": out.stats.trees_found,
        "trees_processed": out.stats.trees_processed,
        "ins_source": out.stats.ins_source,
        "simulated": out.stats.simulated,
    }
    written = write_results(table, results) if results is not None else None
    spath = write_summary(summ, summary) if summary is not None else None
    return ReplayFiles(out, table, summ, Path(rrd) if rrd is not None else None, written, spath)


def per_tree_table(table: pl.DataFrame) -> str:
    """Plain-text table: per tree and distance, off-target % and error (m) for every model."""
    if table.height == 0:
        return "(no trees)"
    models = sorted(table["model"].unique().to_list())
    head = f"{'tree':>4} {'dist m':>6} " + " ".join(f"{m + ' off%':>11} {m + ' err m':>11}" for m in models)
    head += f" {'uncorr err m':>13}"
    lines = [head, "-" * len(head)]
    keys = table.select(["tree_id", "distance_m"]).unique().sort(["tree_id", "distance_m"])
    for tree_id, dist in keys.iter_rows():
        sub = table.filter((pl.col("tree_id") == tree_id) & (pl.col("distance_m") == dist))
        cells = []
        unc = None
        for m in models:
            row = sub.filter(pl.col("model") == m)
            if row.height == 0:
                cells.append(f"{'-':>11} {'-':>11}")
                continue
            off = row["offtarget_pct"][0]
            err = row["error_corrected_m"][0]
            unc = row["error_uncorrected_m"][0] if unc is None else unc
            cells.append(f"{off:>11.2f} {'-' if err is None else f'{err:.4f}':>11}")
        lines.append(
            f"{tree_id:>4} {dist:>6.2f} " + " ".join(cells) + f" {'-' if unc is None else f'{unc:.4f}':>13}"
        )
    return "\n".join(lines)


def run_demo(out_dir: Path, *, duration_s: float = 20.0, seed: int = 7, site: str = "site3") -> str:
    """Simulate a short drive, replay it with every model, write .rrd/results/summary, return a report."""
    from recorder.sim import SimConfig, write_drive

    out_dir.mkdir(parents=True, exist_ok=True)
    drive = out_dir / f"{site}.mcap"
    print(f"simulating {duration_s:g} s on {site} (seed {seed}) -> {drive}", flush=True)
    write_drive(SimConfig(site=site, duration_s=duration_s, seed=seed), drive, progress=True)
    config = ReplayConfig(models=("paper", "so3", "rigid"), workers=default_workers())
    files = replay_drive(
        drive,
        replace(config),
        rrd=out_dir / "replay.rrd",
        results=out_dir / "results.parquet",
        summary=out_dir / "summary.json",
    )
    lines = [files.report(), "", per_tree_table(files.table), ""]
    for model, agg in files.summary["models"].items():
        unc, cor = agg["mean_error_uncorrected_m"], agg["mean_error_corrected_m"]
        if unc is not None and cor is not None:
            lines.append(
                f"{model:>6}: mean error {cor:.4f} m against the truth, {unc:.4f} m uncorrected "
                f"(none/{model} = {unc / cor:.1f}), mean off-target {agg['mean_offtarget_pct']:.2f} %"
            )
    lines += ["", f"open the recording with:  rerun {out_dir / 'replay.rrd'}"]
    return "\n".join(lines)
