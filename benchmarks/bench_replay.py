"""Replay speed and memory on a simulated drive, against a decode-only pass in the same run.

``python -m benchmarks.bench_replay [--minutes 10] [--site site3]``. The drive is simulated once
into a cache folder outside the repository ($XDG_CACHE_HOME/canopycorr, else ~/.cache/canopycorr)
and reused. Each pass runs in its own process so its peak memory (and that of its tree worker) is
its own:

* decode-only: MCAP read + velodyne-decoder over every rotation, nothing else (the baseline);
* full replay: decode, fusion, per-tree correction, density, off-target, and an .rrd holding
  every corrected point and the raw scans as ``--raw`` says (default: the replay's default,
  ``thin``; ``--raw full`` for every raw point, as measured before the raw modes).

Printed: wall times, the ratio full / decode-only (target <= 1.5), the real-time factor (target
>= 20x) and peak memory of both passes; then the same full replay on a 2-minute drive, whose
peak must match the long drive's (memory does not grow with the drive's length).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

CACHE_ENV = "XDG_CACHE_HOME"
SEED = 11
#: The main process notes its resident memory every this many rotations (1 minute at 300 RPM).
RSS_EVERY_SCANS = 300


def cache_dir() -> Path:
    base = Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache")
    out = base / "canopycorr" / "bench"
    out.mkdir(parents=True, exist_ok=True)
    return out


def ensure_drive(site: str, minutes: float) -> Path:
    """The cached simulated drive, simulated (with a progress bar) when missing."""
    from recorder.sim import SimConfig, write_drive

    path = cache_dir() / f"{site}-{minutes:g}min-seed{SEED}.mcap"
    if not path.exists():
        print(f"simulating a {minutes:g}-minute {site} drive into {path} (once; cached)", flush=True)
        tmp = path.with_suffix(".part")
        write_drive(SimConfig(site=site, duration_s=minutes * 60.0, seed=SEED), tmp, progress=True)
        tmp.rename(path)
    return path


def decode_only(drive: Path) -> dict[str, float]:
    """The baseline: read every rotation and decode it with velodyne-decoder; nothing else."""
    from replay.source import DriveSource

    t0, c0 = time.perf_counter(), _cpu_s()
    scans = points = 0
    for scan in DriveSource.open(drive).scans():
        scans += 1
        points += scan.points.shape[0]
    return {"seconds": time.perf_counter() - t0, "cpu_s": _cpu_s() - c0, "scans": scans, "points": points}


def _cpu_s() -> float:
    """CPU time of this process, all its threads (user + system), seconds."""
    t = os.times()
    return t.user + t.system


def full_replay(
    drive: Path,
    *,
    decode_in_worker: bool | None = None,
    boundary_thin_m: float | None = None,
    workers: int | None = None,
    raw: str | None = None,
) -> dict[str, Any]:
    """Everything: decode, trees, correction, density, off-target, .rrd (raw scans per ``raw``).

    ``decode_in_worker`` None: as ``canopycorr replay`` does, in a process of its own beside tree
    workers."""
    from replay.engine import ReplayConfig, default_workers, run_replay
    from replay.memory import rss_mb
    from replay.raw_mode import DEFAULT_RAW
    from replay.rerun_log import RerunLogger, open_recording
    from replay.source import DriveSource

    main_rss: list[float] = []

    def sample(n_scans: int, _points: int) -> None:
        if n_scans % RSS_EVERY_SCANS == 0 and (now := rss_mb()) is not None:
            main_rss.append(now)

    with tempfile.TemporaryDirectory(prefix="canopycorr-bench-") as tmp:
        rrd = Path(tmp) / "bench.rrd"
        t0, c0 = time.perf_counter(), _cpu_s()
        logger = RerunLogger(open_recording(rrd=rrd), raw=raw or DEFAULT_RAW)
        n_workers = default_workers() if workers is None else workers
        config = ReplayConfig(
            workers=n_workers,
            decode_in_worker=n_workers > 0 if decode_in_worker is None else decode_in_worker,
            boundary_thin_m=boundary_thin_m,
        )
        out = run_replay(DriveSource.open(drive), config, logger, progress=sample)
        logger.close()
        seconds = time.perf_counter() - t0
        cpu = _cpu_s() - c0
        size = rrd.stat().st_size
    return {
        "seconds": seconds,
        "scans": out.stats.scans,
        "points": out.stats.points,
        "trees": out.stats.trees_processed,
        "trees_in_main": out.stats.trees_in_main,
        "workers": config.workers,
        "decode_in_worker": config.decode_in_worker,
        "rows": len(out.outcomes),
        "rrd_mb": size / 1e6,
        "tree_worker_peak_mb": out.stats.worker_peak_mb,
        "cpu_s": cpu + out.stats.worker_cpu_s,
        "main_cpu_s": cpu,
        "worker_cpu_s": out.stats.worker_cpu_s,
        "main_rss_mb": main_rss,
        "worker_rss_mb": list(out.stats.worker_rss_mb),
    }


def _run_pass(
    kind: str,
    drive: Path,
    boundary_thin_m: float | None = None,
    workers: int | None = None,
    raw: str | None = None,
) -> dict[str, Any]:
    """One pass in a fresh process; returns its timings and peak memory."""
    cmd = [sys.executable, "-m", "benchmarks.bench_replay", "--pass", kind, "--drive", str(drive)]
    if raw is not None:
        cmd += ["--raw", raw]
    if workers is not None:
        cmd += ["--workers", str(workers)]
    if boundary_thin_m is not None:
        cmd += ["--boundary-thin", str(boundary_thin_m)]
    done = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return dict(json.loads(done.stdout.strip().splitlines()[-1]))


def _drive_seconds(drive: Path) -> float:
    """Seconds from the first to the last rotation."""
    from replay.reader import lidar_time_bounds

    first, last = lidar_time_bounds(drive)
    return (last - first) / 1e9


def _held_per_minute(drives: list[tuple[Path, float]]) -> float:
    """Resident MB a minute of drive of the one record held whole, the INS timeline with its
    interpolator: built for a short and a long drive in turn, each measured with the freed
    temporaries handed back, the difference over the difference in minutes (one-time costs of
    the first read cancel out)."""
    from replay.memory import release_free_memory, rss_mb
    from replay.reader import build_timeline, read_ins

    held: list[float] = []
    for drive, _ in drives:
        timeline = build_timeline(read_ins(drive))
        release_free_memory()
        held.append(rss_mb() or float("nan"))
        del timeline
        release_free_memory()
    (_, short_min), (_, long_min) = drives
    return (held[1] - held[0]) / (long_min - short_min)


def _mb_list(values: list[float]) -> str:
    return " ".join(f"{v:.0f}" for v in values) + " MB" if values else "(not available)"


def _half_growth(values: list[float]) -> float:
    """Drift over the second half of the samples (MB): the least-squares line through them, from
    its first sample to its last, so one high or low sample (the heap trims' saw-tooth) weighs
    little."""
    import numpy as np

    half = values[len(values) // 2 :]
    if len(half) < 2:
        return 0.0
    slope = float(np.polyfit(np.arange(len(half)), np.asarray(half), 1)[0])
    return slope * (len(half) - 1)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="length of the long drive")
    parser.add_argument("--short-minutes", type=float, default=2.0, help="length of the memory-check drive")
    parser.add_argument("--site", default="site3")
    parser.add_argument("--variant", action="store_true", help="also time decoding in the main process")
    parser.add_argument(
        "--boundary-thin",
        type=float,
        default=None,
        metavar="M",
        help="also time the full replay with boundaries thinned to M-metre cells (not MATLAB's outline)",
    )
    parser.add_argument("--workers", type=int, default=None, help="tree workers (default: one per core)")
    parser.add_argument("--raw", default=None, help="raw scans in the .rrd: thin (default), full, none")
    parser.add_argument("--pass", dest="kind", choices=("decode", "full", "full2"), help=argparse.SUPPRESS)
    parser.add_argument("--drive", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)

    if args.kind is not None:  # a measured pass inside its own process
        if args.kind == "decode":
            result = decode_only(args.drive)
        else:
            result = full_replay(
                args.drive,
                decode_in_worker=False if args.kind == "full2" else None,
                boundary_thin_m=args.boundary_thin,
                workers=args.workers,
                raw=args.raw,
            )
        from replay.memory import peak_rss_mb

        result |= {"peak_mb": peak_rss_mb(), "worker_peak_mb": result.get("tree_worker_peak_mb", 0.0)}
        print(json.dumps(result))
        return

    from benchmarks.bytecode import compile_project

    print(compile_project())
    long_drive = ensure_drive(args.site, args.minutes)
    short_drive = ensure_drive(args.site, args.short_minutes)
    span = _drive_seconds(long_drive)
    print(
        f"drive: {long_drive.name}, {span:.0f} s of data, {long_drive.stat().st_size / 1e6:.0f} MB",
        flush=True,
    )
    base = _run_pass("decode", long_drive)
    print(
        f"decode-only: {base['seconds']:.1f} s for {base['scans']:.0f} scans, "
        f"{base['points'] / 1e6:.1f} M points ({span / base['seconds']:.0f}x real time), "
        f"peak {base['peak_mb']:.0f} MB",
        flush=True,
    )
    full = _run_pass("full", long_drive, workers=args.workers, raw=args.raw)
    ratio = full["seconds"] / base["seconds"]
    print(
        f"full replay: {full['seconds']:.1f} s, {full['trees']:.0f} trees ({full['trees_in_main']:.0f} "
        f"run by the main process, the rest by {full['workers']:.0f} tree worker(s)), "
        f"{full['rows']:.0f} result rows, "
        f".rrd {full['rrd_mb']:.0f} MB, peak {full['peak_mb']:.0f} MB "
        f"(+ largest tree worker {full['worker_peak_mb']:.0f} MB)"
    )
    print(f"ratio full / decode-only: {ratio:.2f}x (target <= 1.5x)")
    # The decoding process reports no CPU time: the decode-only pass's stands in for it.
    decoder = base["cpu_s"] if full["decode_in_worker"] else 0.0
    work = full["cpu_s"] + decoder
    print(
        f"CPU work: full {work:.1f} s (main {full['main_cpu_s']:.1f} s + tree workers "
        f"{full['worker_cpu_s']:.1f} s"
        + (f" + decoding, about the decode-only pass's {decoder:.1f} s" if decoder else "")
        + f") vs decode-only {base['cpu_s']:.1f} s = {work / base['cpu_s']:.2f}x; on {os.cpu_count()} "
        f"free cores the wall-clock floor is about "
        f"{max(full['main_cpu_s'], decoder, work / (os.cpu_count() or 1)) / base['cpu_s']:.2f}x "
        "(the busiest process or the work shared out, against decode-only; other load shows in wall times)"
    )
    print(f"real-time factor: {span / full['seconds']:.1f}x (target >= 20x)", flush=True)
    if args.boundary_thin is not None:
        thin = _run_pass("full", long_drive, args.boundary_thin, args.workers)
        print(
            f"variant, boundaries thinned to {args.boundary_thin:g} m cells: {thin['seconds']:.1f} s, "
            f"ratio {thin['seconds'] / base['seconds']:.2f}x, CPU {thin['cpu_s']:.1f} s (main "
            f"{thin['main_cpu_s']:.1f} s + tree workers {thin['worker_cpu_s']:.1f} s), "
            f"{span / thin['seconds']:.1f}x real time",
            flush=True,
        )
    if args.variant:
        alt = _run_pass("full2", long_drive)
        print(
            f"variant, decoding in the main process: {alt['seconds']:.1f} s, "
            f"ratio {alt['seconds'] / base['seconds']:.2f}x, peak {alt['peak_mb']:.0f} MB",
            flush=True,
        )
    short = _run_pass("full", short_drive, workers=args.workers, raw=args.raw)
    ins_mb = _held_per_minute([(short_drive, args.short_minutes), (long_drive, args.minutes)])
    print(
        f"memory vs length: {args.short_minutes:g}-minute drive peak {short['peak_mb']:.0f} MB "
        f"(+ worker {short['worker_peak_mb']:.0f} MB) vs {args.minutes:g}-minute {full['peak_mb']:.0f} MB "
        f"(+ worker {full['worker_peak_mb']:.0f} MB): ratio {full['peak_mb'] / short['peak_mb']:.2f}"
    )
    print(f"resident memory along the {args.minutes:g}-minute drive:")
    print(f"  main process, every minute of drive: {_mb_list(full['main_rss_mb'])}")
    from replay.tree_worker import RSS_EVERY_JOBS

    print(f"  busiest tree worker, every {RSS_EVERY_JOBS} trees: {_mb_list(full['worker_rss_mb'])}")
    main_drift, worker_drift = _half_growth(full["main_rss_mb"]), _half_growth(full["worker_rss_mb"])
    print(
        "  drift over the second half (least-squares line): "
        f"main {main_drift:+.1f} MB, worker {worker_drift:+.1f} MB"
    )
    print(
        f"held whole for the drive: the INS timeline with its interpolator, {ins_mb:.2f} MB a minute "
        "(main process and each tree worker), and the results rows; everything else is bounded "
        "(band scans of a few metres, a few queued tree jobs, a few seconds of truth per tree, the "
        "Rerun sink waited on every 1.5 M points)"
    )


if __name__ == "__main__":
    main()
