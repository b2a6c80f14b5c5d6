"""The offline prescription twin's cost: a replay with ``--prescription-out``'s stage against the
same replay without it, in the same run.

    python -m benchmarks prescription                       # 120 s of site3 (seed 7), simulated first
    python -m benchmarks.bench_prescription --drive D.mcap --repeats 3

Each repeat replays the drive headless twice, plain and with the stage (alternating, so a busy
neighbour inflates both alike), and times the stage's own calls (slicing, prescribing every
model and distance, scoring against the truth). The default replay has no stage and pays nothing.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from canopycorr.correction import MODEL_NAMES
from canopycorr.timeline import InsTimeline
from recorder.sim import SimConfig, write_drive
from replay.band import BandScan
from replay.engine import ReplayConfig, default_workers, run_replay
from replay.prescription_run import prescription_stage
from replay.prescription_stage import PrescriptionStage
from replay.source import DriveSource


class TimedStage:
    """The prescription stage with its own calls timed: CPU seconds of the calling thread, which
    other processes on a shared machine do not inflate."""

    def __init__(self, stage: PrescriptionStage) -> None:
        self.stage = stage
        self.seconds = 0.0

    def add(self, band: BandScan, timeline: InsTimeline) -> None:
        t0 = time.thread_time()
        self.stage.add(band, timeline)
        self.seconds += time.thread_time() - t0

    def finish(self, timeline: InsTimeline) -> None:
        t0 = time.thread_time()
        self.stage.finish(timeline)
        self.seconds += time.thread_time() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--drive", default=None, help="a drive to replay (default: simulate one)")
    p.add_argument("--duration", type=float, default=120.0, help="seconds of simulated drive")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--workers", type=int, default=None, help="tree workers (default: cores - 1)")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        drive = Path(a.drive) if a.drive else Path(tmp) / "drive.mcap"
        if a.drive is None:
            print(f"simulating {a.duration:g} s of site3 ...", flush=True)
            write_drive(SimConfig(site="site3", duration_s=a.duration, seed=7), drive)
        workers = default_workers() if a.workers is None else a.workers
        config = ReplayConfig(models=MODEL_NAMES, workers=workers)
        plain, staged, own = [], [], []
        seconds = a.duration
        for k in range(a.repeats):
            t0 = time.perf_counter()
            run_replay(drive, config)
            plain.append(time.perf_counter() - t0)
            source = DriveSource.open(drive)
            timed = TimedStage(prescription_stage(source, config, None))
            t0 = time.perf_counter()
            out = run_replay(source, config, stages=(timed,))
            staged.append(time.perf_counter() - t0)
            own.append(timed.seconds)
            if out.timeline is not None:
                seconds = out.timeline.t_end - out.timeline.t_start
            st = timed.stage
            print(
                f"repeat {k + 1}: plain {plain[-1]:.1f} s, with the stage {staged[-1]:.1f} s "
                f"(stage's own calls {own[-1]:.1f} s CPU; {st.slices} slices, {len(st.block)} "
                f"prescriptions, {out.stats.scans} scans)",
                flush=True,
            )
    ratio = [s / q for s, q in zip(staged, plain, strict=True)]
    print(
        f"with/without the prescription stage: {min(ratio):.2f}-{max(ratio):.2f}x wall; the stage's own "
        f"calls {statistics.median(own):.1f} s CPU ({min(own) / seconds * 1000:.0f}-"
        f"{max(own) / seconds * 1000:.0f} ms a drive second, 4 models x 3 distances)"
    )


if __name__ == "__main__":
    main()
