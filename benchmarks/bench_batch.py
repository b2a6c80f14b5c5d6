"""Fleet replays: eight drives one after another, on the ``local`` engine and on a local Ray
instance, in one run, printed as ratios.

``python -m benchmarks.bench_batch [--drives 8] [--seconds 60]``. The drives (sites 1-3 in turn,
one seed each) are simulated once into the benchmarks' cache folder and reused. Each variant
writes the same outputs (results, .rrd with every point, summary) into a fresh temporary folder:

* sequential: ``replay_drive`` on each drive in turn, as ``canopycorr replay`` runs one drive
  (the default tree pool: one worker beside the main process);
* local: ``batch_replay --engine local``: one drive per core (``--workers 0``), spawned processes;
* ray: ``batch_replay --engine ray``: the same on a local Ray instance the batch starts and stops.

Printed besides wall times: each drive's own replay time in the batch (one core), the Ray
instance's start + stop alone, and from those what a cluster of N machines would take.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.bench_replay import cache_dir

SITES = ("site1", "site2", "site3")
MODELS = ("paper", "so3", "rigid")


def ensure_drives(n: int, seconds: float) -> list[Path]:
    """``n`` cached drives of ``seconds`` each, simulated when missing."""
    from recorder.sim import SimConfig, write_drive

    drives = []
    for i in range(n):
        site, seed = SITES[i % len(SITES)], 100 + i
        path = cache_dir() / f"batch-{site}-{seconds:g}s-seed{seed}.mcap"
        if not path.exists():
            print(f"simulating {path.name} (once; cached)", flush=True)
            tmp = path.with_suffix(".part")
            write_drive(SimConfig(site=site, duration_s=seconds, seed=seed), tmp)
            tmp.rename(path)
        drives.append(path)
    return drives


def sequential(drives: list[Path], out: Path) -> dict[str, Any]:
    from replay.engine import ReplayConfig, default_workers
    from replay.run import replay_drive

    config = ReplayConfig(models=MODELS, workers=default_workers())
    t0 = time.perf_counter()
    trees = 0
    for d in drives:
        files = replay_drive(
            d, config, rrd=out / f"{d.stem}.rrd", results=out / f"{d.stem}.parquet", progress=False
        )
        trees += files.output.stats.trees_processed
    return {"seconds": time.perf_counter() - t0, "trees": trees, "per_drive": []}


def batch(drives: list[Path], out: Path, engine: str) -> dict[str, Any]:
    from replay.batch.fleet import BatchSettings, batch_replay
    from replay.engine import ReplayConfig

    config = ReplayConfig(models=MODELS, workers=0)
    t0 = time.perf_counter()
    report = batch_replay([str(d) for d in drives], out, config, BatchSettings(engine=engine, progress=False))
    seconds = time.perf_counter() - t0
    if report.failed:
        raise SystemExit(f"{engine}: {len(report.failed)} drive(s) failed: {report.failed[0].error}")
    return {
        "seconds": seconds,
        "trees": sum(o.trees for o in report.outcomes),
        "per_drive": [o.seconds for o in report.outcomes],
    }


def ray_start_stop() -> float:
    """A local Ray instance as the batch starts it, started and stopped with nothing to run."""
    from replay.batch.ray_engine import ray_session

    t0 = time.perf_counter()
    with ray_session(None):
        pass
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_batch", description=__doc__)
    ap.add_argument("--drives", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args(argv)
    drives = ensure_drives(args.drives, args.seconds)
    cores = os.cpu_count() or 1
    print(
        f"{len(drives)} drives of {args.seconds:g} s, models {', '.join(MODELS)}, {cores} cores", flush=True
    )
    runs: dict[str, dict[str, Any]] = {}
    for name in ("sequential", "local", "ray"):
        out = Path(tempfile.mkdtemp(prefix=f"bench-batch-{name}-"))
        try:
            runs[name] = sequential(drives, out) if name == "sequential" else batch(drives, out, name)
        finally:
            shutil.rmtree(out, ignore_errors=True)
        r = runs[name]
        print(
            f"{name:>10}: {r['seconds']:6.1f} s wall, {r['trees']} trees, "
            f"{r['trees'] / r['seconds']:.1f} trees/s"
        )
    ray_overhead = ray_start_stop()
    base = runs["sequential"]["seconds"]
    for name in ("local", "ray"):
        print(f"sequential / {name}: {base / runs[name]['seconds']:.2f}x")
    print(f"ray / local: {runs['ray']['seconds'] / runs['local']['seconds']:.2f}x")
    per_drive = runs["local"]["per_drive"]
    cost = statistics.median(per_drive)
    print(
        f"one drive in the batch (one core): median {cost:.1f} s "
        f"(range {min(per_drive):.1f}-{max(per_drive):.1f}); "
        f"a local Ray instance's start + stop alone: {ray_overhead:.1f} s"
    )
    # Per-task overhead on Ray beyond the start: what the ray run took over its ideal schedule.
    ideal = math.ceil(len(drives) / cores) * cost
    extra = runs["ray"]["seconds"] - ray_overhead - ideal
    print(
        f"ray run beyond start + stop and {math.ceil(len(drives) / cores)} rounds of a drive: {extra:+.1f} s"
    )
    for machines in (1, 4, 16):
        slots = machines * cores
        for n in (100, 1000):
            est = ray_overhead + math.ceil(n / slots) * cost
            print(
                f"  estimate: {n} drives of {args.seconds:g} s on {machines} x {cores}-core machines: "
                f"{est / 60:.1f} min"
            )


if __name__ == "__main__":
    main()
