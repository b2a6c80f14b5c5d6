"""Benchmark: one tree frame of 15,000 points through the method, against a bare numpy rotation.

``python -m benchmarks.bench_core [--points N] [--repeats R]``. Target: at most 50 ms per frame on
one core for crop, MSAC ground removal, three sensor-to-nozzle distances, density maps, boundaries
(exact, on every canopy point) and off-target. The baseline, measured in the same run, is the
plain ``points @ R.T`` rotation of the same points; the breakdown times each step on its own.
``process_tree`` is timed twice: wall time, and the CPU time of the measuring thread
(``time.thread_time``), which other processes on a shared machine do not inflate.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

import numpy as np
import shapely
from numpy.typing import NDArray

from canopycorr.boundary import boundary_polygon, offtarget
from canopycorr.correction import correct
from canopycorr.density import DensityMap, density_map, shared_grid
from canopycorr.frames import attitude_to_matrix, nozzle_lever_arm
from canopycorr.ground import Roi, remove_ground
from canopycorr.pipeline import FAST_BOUNDARY_THIN_M, PipelineConfig, TreeFrame, process_tree
from canopycorr.timeline import InsTimeline

FloatArray = NDArray[np.float64]
TARGET_MS = 50.0
ROI = Roi(x=(-1.0, 1.0), y=(-3.75, -1.25), z=(-2.0, 2.0))


def synthetic_frame(n_points: int, seed: int = 0) -> FloatArray:
    """A tree frame in base_link: sloped ground 1.7 m below, a spindle canopy 2.5 m to the right.

    About 30% ground, 60% canopy surface facing the sensor, 5% scattered points, 5% outside the ROI.
    """
    rng = np.random.default_rng(seed)
    n_ground, n_noise, n_out = int(0.30 * n_points), int(0.05 * n_points), int(0.05 * n_points)
    n_canopy = n_points - n_ground - n_noise - n_out
    gx, gy = rng.uniform(-1.0, 1.0, n_ground), rng.uniform(-3.7, -1.3, n_ground)
    ground = np.c_[gx, gy, -1.7 + 0.05 * gx - 0.08 * (gy + 2.5) + rng.normal(0, 0.02, n_ground)]
    h = rng.uniform(0.4, 3.5, n_canopy)  # height above ground
    radius = 0.6 * (1.0 - h / 4.0) * np.sqrt(rng.uniform(0.3, 1.0, n_canopy))
    phi = rng.uniform(-np.pi / 2, np.pi / 2, n_canopy)  # the half facing the sensor (+y)
    canopy = np.c_[radius * np.sin(phi), -2.5 + radius * np.cos(phi), -1.7 + h]
    noise = rng.uniform([-1.0, -3.7, -1.6], [1.0, -1.3, 1.9], (n_noise, 3))
    outside = rng.uniform([1.2, -6.0, -2.0], [3.0, 2.0, 2.0], (n_out, 3))
    pts = np.concatenate([ground, canopy, noise, outside])
    return pts[rng.permutation(pts.shape[0])]


def synthetic_timeline(duration_s: float = 12.0, rate_hz: float = 50.0) -> InsTimeline:
    """A 1.25 m/s drive heading 136 deg over rolling, sloped ground (attitude in degrees)."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    roll = 8.0 + 3.0 * np.sin(0.4 * t)
    pitch = 10.0 + 4.0 * np.sin(0.3 * t + 0.5)
    yaw = 136.0 + 0.5 * np.sin(0.2 * t)
    s = 1.25 * t
    heading = np.deg2rad(136.0)
    pos = np.c_[s * np.sin(heading), s * np.cos(heading), 0.17 * s]
    return InsTimeline(t, roll, pitch, yaw, pos)


def _median_ms(
    fn: Callable[[], object], repeats: int, clock: Callable[[], float] = time.perf_counter
) -> float:
    """Median time of ``fn`` in ms on ``clock`` (wall by default; ``time.thread_time`` for CPU)."""
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return statistics.median(times) * 1e3


def _density_maps(canopy: FloatArray, corrected: list[FloatArray]) -> list[DensityMap]:
    grid = shared_grid(canopy, *corrected)
    return [density_map(c, grid) for c in (canopy, *corrected)]


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_core", description=__doc__)
    parser.add_argument("--points", type=int, default=15_000)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()

    # "On one core": pin the process to a single CPU for the measurement (Linux), then restore.
    pinned = hasattr(os, "sched_setaffinity")
    previous = os.sched_getaffinity(0) if pinned else set()
    if pinned:
        os.sched_setaffinity(0, {min(previous)})
    try:
        _run(args.points, args.repeats, pinned)
    finally:
        if pinned:
            os.sched_setaffinity(0, previous)


def _run(n_points: int, repeats: int, pinned: bool) -> None:
    pts = synthetic_frame(n_points)
    timeline = synthetic_timeline()
    config = PipelineConfig(roi=ROI)
    frame = TreeFrame(tree_id=0, t_ref_s=2.0, points_body=pts)
    rotation = attitude_to_matrix(2.0, 5.0, 1.0)

    baseline = _median_ms(lambda: pts @ rotation.T, repeats)
    total = _median_ms(lambda: process_tree(frame, timeline, config), repeats)
    # CPU time of this thread: what one core spends, unaffected by other processes on the machine.
    total_cpu = _median_ms(lambda: process_tree(frame, timeline, config), repeats, time.thread_time)
    all_models = PipelineConfig(roi=ROI, models=("paper", "so3", "rigid"))
    total_all = _median_ms(lambda: process_tree(frame, timeline, all_models), max(5, repeats // 3))

    cropped = ROI.crop(pts)
    canopy, fit = remove_ground(cropped, seed=config.seed)
    pose_ref = timeline.pose_at(frame.t_ref_s)
    sprays = [timeline.pose_at(timeline.time_after(frame.t_ref_s, d)) for d in config.distances_m]
    nozzles = [nozzle_lever_arm(d) for d in config.distances_m]
    corrected = [correct("paper", canopy, pose_ref, s, n) for s, n in zip(sprays, nozzles, strict=True)]
    grid = shared_grid(canopy, *corrected)
    thin = config.boundary_thin_m
    poly_s = boundary_polygon(canopy[:, [0, 2]], thin_cell_m=thin)
    polys = [boundary_polygon(c[:, [0, 2]], thin_cell_m=thin) for c in corrected]
    r = repeats
    steps = {
        "ROI crop": _median_ms(lambda: ROI.crop(pts), r),
        "MSAC ground removal": _median_ms(lambda: remove_ground(cropped, seed=config.seed), r),
        "poses + time_after x3": _median_ms(
            lambda: [timeline.pose_at(timeline.time_after(frame.t_ref_s, d)) for d in config.distances_m], r
        ),
        "paper correction x3": _median_ms(
            lambda: [correct("paper", canopy, pose_ref, s, n) for s, n in zip(sprays, nozzles, strict=True)],
            r,
        ),
        "shared grid + density x4": _median_ms(lambda: _density_maps(canopy, corrected), r),
        "boundaries x4": _median_ms(
            lambda: [boundary_polygon(c[:, [0, 2]], thin_cell_m=thin) for c in (canopy, *corrected)], r
        ),
        "off-target x3": _median_ms(lambda: [offtarget(poly_s, p) for p in polys], r),
    }
    print(
        f"tree frame: {pts.shape[0]} points, {cropped.shape[0]} in ROI, {fit.n_inliers} ground, "
        f"{canopy.shape[0]} canopy; grid {grid.shape}; boundaries "
        f"{'exact' if thin is None else f'thinned to {thin} m'}; "
        f"{len(config.distances_m)} distances, model(s) {', '.join(config.models)}; "
        f"{'pinned to one CPU' if pinned else 'not pinned (no sched_setaffinity)'}"
    )
    print(f"baseline  numpy rotation of {pts.shape[0]} points: {baseline * 1e3:8.1f} us")
    print(
        f"process_tree (median of {r}), wall:         {total:8.2f} ms  = {total / baseline:,.0f}x baseline"
        f"  (target <= {TARGET_MS:.0f} ms: {'met' if total <= TARGET_MS else 'MISSED'})"
    )
    print(
        f"process_tree (median of {r}), thread CPU:   {total_cpu:8.2f} ms  "
        f"(target <= {TARGET_MS:.0f} ms: {'met' if total_cpu <= TARGET_MS else 'MISSED'}; "
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs)"
    )
    print(
        f"process_tree, 3 models x 3 distances:       {total_all:8.2f} ms  "
        f"= {total_all / baseline:,.0f}x baseline"
    )
    fast = FAST_BOUNDARY_THIN_M
    thin_ms = _median_ms(lambda: boundary_polygon(canopy[:, [0, 2]], thin_cell_m=fast), r)
    exact = shapely.Polygon(boundary_polygon(canopy[:, [0, 2]]))
    thinned = shapely.Polygon(boundary_polygon(canopy[:, [0, 2]], thin_cell_m=fast))
    differs = exact.symmetric_difference(thinned).area / exact.area * 100
    print(
        f"one boundary with the opt-in {fast} m thinning: {thin_ms:.1f} ms; on this frame its outline "
        f"differs by {differs:.2f}% of the area (symmetric difference; orchard trees: bench_boundary)"
    )
    print("breakdown (each step timed alone, median):")
    for name, ms in steps.items():
        print(f"  {name:<26s} {ms:8.2f} ms  {ms / baseline:10,.0f}x baseline")


if __name__ == "__main__":
    main()
