"""Replays of simulated drives scored against their ground truth, and read back from the .rrd."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from polars.testing import assert_frame_equal
from replay_fixtures import rrd_entity_paths, rrd_entity_rows, rrd_points, rrd_static_column, sim_drive

from blueprints import paths
from blueprints.review import blueprint_views, build_blueprint
from canopycorr.pipeline import TreeResult
from canopycorr.timeline import InsTimeline
from replay.engine import ReplayConfig, run_replay
from replay.rerun_log import RAW_RADIUS
from replay.rerun_style import CORRECTED_COLORS, SCANNED_COLOR, series_color
from replay.results import results_table, summarize
from replay.run import replay_drive

ALL_MODELS = ("paper", "so3", "rigid")


@pytest.mark.slow
@pytest.mark.parametrize("site", ["site1", "site2", "site3"])
def test_rigid_cuts_the_error_five_fold(site: str, sim_cache: Path) -> None:
    """Every model scored against the truth; rigid (with per-point deskew) at least 5x closer."""
    drive = sim_drive(sim_cache, site)
    out = run_replay(drive, ReplayConfig(models=ALL_MODELS, workers=0, deskew=True))
    table = results_table(out.outcomes)
    assert table["tree_id"].n_unique() >= 3
    assert table["error_corrected_m"].null_count() == 0
    summary = summarize(table)["models"]
    figures = {m: (s["mean_error_uncorrected_m"], s["mean_error_corrected_m"]) for m, s in summary.items()}
    print(f"\n{site}: " + ", ".join(f"{m} {c:.4f} m (none {u:.4f} m)" for m, (u, c) in figures.items()))
    unc, rigid = figures["rigid"]
    assert rigid * 5 <= unc, f"{site}: rigid {rigid:.4f} m vs uncorrected {unc:.4f} m"
    # At every distance on its own rigid is at least twice as close as no correction.
    for d, agg in summary["rigid"]["by_distance"].items():
        assert agg["mean_error_corrected_m"] * 2 <= agg["mean_error_uncorrected_m"], d


def _expected_world(points: np.ndarray, timeline: InsTimeline, t_ref_s: float) -> np.ndarray:
    """Points in base_link at the reference time moved into the world with that pose (float64)."""
    pose = timeline.pose_at(t_ref_s)
    return np.asarray(points, dtype=np.float64) @ pose.rotation.T + pose.translation


def _assert_tree_rows(
    rrd: Path,
    entity: str,
    clouds: dict[int, tuple[float, np.ndarray]],
    tl: InsTimeline,
    color: tuple[int, int, int],
) -> None:
    """One row per tree on the entity: its time, its tree id on every point, its points in the
    world, in the entity's one colour."""
    rgba = (color[0] << 24) | (color[1] << 16) | (color[2] << 8) | 0xFF
    rows = rrd_points(rrd, entity)
    assert len(rows) == len(clouds), entity
    assert sum(r.positions.shape[0] for r in rows) == sum(c.shape[0] for _, c in clouds.values())
    seen = set()
    for row in rows:
        assert row.class_ids.size == row.positions.shape[0] > 0, entity
        tree_id = int(row.class_ids[0])
        assert np.all(row.class_ids == tree_id), entity
        assert row.colors.size >= 1 and np.all(row.colors == rgba), entity
        seen.add(tree_id)
        t_ref, body = clouds[tree_id]
        assert row.clock_ns == round(t_ref * 1e9)
        want = _expected_world(body, tl, t_ref)
        # float32 on the wire: within one float32 step of the exact world coordinates.
        ulp = np.spacing(np.abs(want).astype(np.float32)).astype(np.float64)
        assert np.all(np.abs(row.positions.astype(np.float64) - want) <= ulp), (entity, tree_id)
    assert seen == set(clouds), entity


@pytest.mark.slow
def test_rrd_holds_every_stage(sim_cache: Path, tmp_path: Path) -> None:
    drive = sim_drive(sim_cache, "site3")
    rrd = tmp_path / "replay.rrd"
    config = ReplayConfig(models=("paper", "rigid"), workers=1, keep_points=True)
    files = replay_drive(drive, config, rrd=rrd, progress=False, raw="full")
    stats, table = files.output.stats, files.table
    assert stats.simulated and stats.ins_source == "/ins/solution"
    timeline = files.output.timeline
    assert timeline is not None

    rows, instances, timelines = rrd_entity_rows(rrd, paths.LIDAR_SCAN)
    assert (rows, instances) == (stats.scans, stats.points)
    assert {paths.TIMELINE_CLOCK, paths.TIMELINE_SCAN, paths.TIMELINE_ROW_DISTANCE} <= timelines

    # Trees: one fixed entity per cloud kind, one row per tree, points in world coordinates.
    results = [o.result for o in files.output.outcomes]
    assert all(isinstance(r, TreeResult) for r in results)
    full = [r for r in results if isinstance(r, TreeResult)]
    scanned = {r.tree_id: (r.t_ref_s, r.scanned_points) for r in full}
    assert len(scanned) == stats.trees_processed >= 3
    _assert_tree_rows(rrd, paths.TREES_SCANNED, scanned, timeline, SCANNED_COLOR)
    for model, dist in table.select(["model", "distance_m"]).unique().iter_rows():
        mine = [r for r in full if r.model == model and r.distance_m == dist]
        assert sum(r.n_points_canopy for r in mine) == sum(r.corrected_points.shape[0] for r in mine)
        corrected = {r.tree_id: (r.t_ref_s, r.corrected_points) for r in mine}
        _assert_tree_rows(
            rrd, paths.tree_corrected(model, dist), corrected, timeline, CORRECTED_COLORS[model]
        )
    counts = {
        p: rrd_entity_rows(rrd, p)[:2] for p in paths.tree_entities(("paper", "rigid"), (2.44, 4.88, 7.32))
    }
    n_canopy = int(table.unique("tree_id")["n_points"].sum())
    assert counts[paths.TREES_SCANNED] == (stats.trees_processed, n_canopy)
    tree_paths = {p for p in rrd_entity_paths(rrd) if p.startswith(paths.TREES)}
    assert tree_paths == {p for p, (n, _) in counts.items() if n}

    n_rows = table.filter(pl.col("model") == "rigid").filter(pl.col("distance_m") == 2.44).height
    off_rows, off_values, _ = rrd_entity_rows(rrd, paths.offtarget_series("rigid", 2.44))
    assert off_rows == off_values == n_rows
    err_rows = rrd_entity_rows(rrd, paths.error_series("rigid", 2.44))[0]
    assert err_rows == n_rows

    # Series styled per model (its colour, darker with distance; no correction in grey).
    def rgba(c: tuple[int, int, int]) -> int:
        return (c[0] << 24) | (c[1] << 16) | (c[2] << 8) | 0xFF

    # Per-tree series as points (a line would join neighbouring trees), never as lines.
    rigid = paths.offtarget_series("rigid", 2.44)
    assert rrd_static_column(rrd, rigid, "SeriesPoints:colors") == [rgba(CORRECTED_COLORS["rigid"])]
    assert rrd_static_column(rrd, rigid, "SeriesPoints:names") == ["rigid 2.44 m"]
    assert rrd_static_column(rrd, rigid, "SeriesLines:colors") == []
    # Raw scans coloured by intensity, per point, per scan: no static colour that would shadow them.
    assert rrd_static_column(rrd, paths.LIDAR_SCAN, "Points3D:colors") == []
    assert rrd_static_column(rrd, paths.LIDAR_SCAN, "Points3D:radii") == [pytest.approx(RAW_RADIUS)]
    last = rrd_points(rrd, paths.LIDAR_SCAN)[-1]
    assert last.colors.size == last.positions.shape[0] > 0 and np.unique(last.colors).size > 1
    none_far = paths.error_series("none", 7.32)
    assert rrd_static_column(rrd, none_far, "SeriesPoints:colors") == [rgba(series_color("none", 2, 3))]
    # The uncorrected baseline of the off-target, one value per tree and distance.
    assert rrd_entity_rows(rrd, paths.offtarget_series("none", 2.44))[0] == n_rows
    # The true canopy, one row per tree and distance, and the end-of-drive views.
    truth_rows = rrd_points(rrd, paths.tree_true(2.44))
    assert len(truth_rows) == n_rows and all(r.colors.size >= 1 for r in truth_rows)
    present = rrd_entity_paths(rrd)
    for path in (paths.MAP_TREES, paths.MAP_TRACK, paths.TOP_TREES, paths.TOP_TRACK, paths.LEGEND):
        assert path in present, path
    for model in ("paper", "rigid", "none"):
        assert paths.by_distance("offtarget", model) in present
    assert paths.density_before(2.44) in present and paths.density_after("rigid", 2.44) in present
    att_rows = rrd_entity_rows(rrd, paths.attitude_series("roll"))[0]
    assert att_rows == files.output.timeline.t_s.size  # type: ignore[union-attr]
    assert rrd_entity_rows(rrd, paths.VEHICLE)[0] == att_rows
    assert rrd_entity_rows(rrd, paths.RESULTS, static=True)[0] == 1

    fresh = tmp_path / "fresh.rbl"
    build_blueprint(models=("paper", "rigid")).save(paths.APP_ID, fresh)
    assert blueprint_views(rrd) == blueprint_views(fresh)


@pytest.mark.slow
def test_entity_paths_do_not_grow_with_the_drive(sim_cache: Path, tmp_path: Path) -> None:
    """A longer drive has more trees, but the very same entity paths (each costs SDK memory)."""
    # One distance, reached by every tree of both drives (farther ones drop out near the end).
    config = ReplayConfig(models=("rigid",), distances_m=(2.44,), workers=0)
    found = {}
    for seconds in (6.0, 10.0):
        drive = sim_drive(sim_cache, "site3", seconds=seconds)
        rrd = tmp_path / f"replay-{seconds:g}s.rrd"
        files = replay_drive(drive, config, rrd=rrd, progress=False)
        found[seconds] = (files.output.stats.trees_processed, rrd_entity_paths(rrd))
    (short_trees, short_paths), (long_trees, long_paths) = found[6.0], found[10.0]
    assert 0 < short_trees < long_trees
    assert short_paths == long_paths
    assert {p for p in long_paths if p.startswith(paths.TREES)} == set(
        paths.tree_entities(("rigid",), (2.44,))
    )


@pytest.mark.slow
def test_deskew_lowers_the_rigid_error(sim_cache: Path) -> None:
    drive = sim_drive(sim_cache, "site3")
    plain = results_table(run_replay(drive, ReplayConfig(models=("rigid",), workers=0)).outcomes)
    deskew = results_table(
        run_replay(drive, ReplayConfig(models=("rigid",), workers=0, deskew=True)).outcomes
    )
    a = float(np.mean(plain["error_corrected_m"].to_numpy()))
    b = float(np.mean(deskew["error_corrected_m"].to_numpy()))
    print(f"\nsite3 rigid: {a:.4f} m plain, {b:.4f} m deskewed")
    assert b < a


def _without_solutions(src: Path, out: Path) -> Path:
    """The same drive with /ins/solution (and its viewer copies) left out: only the raw INS bytes."""
    from recorder import logformat as lf
    from recorder.reading import open_drive
    from recorder.writer import DriveWriter

    with open_drive(src) as drive:
        meta = drive.metadata()
        meta.pop(lf.METADATA_CLOSE, None)
        with DriveWriter(out, metadata=meta, fsync=False) as w:
            # the position packets stay: they carry the LiDAR's GPS time (without them it free-runs)
            topics = [
                lf.TOPIC_VELODYNE_PACKETS,
                lf.TOPIC_VELODYNE_POSITION,
                lf.TOPIC_INS_RAW,
                lf.TOPIC_TRUTH_POSE,
            ]
            for m in drive.messages(topics):
                msg = m.decode()
                if m.topic == lf.TOPIC_VELODYNE_POSITION:
                    w.write_position_packet(msg.receive_ns, msg.data, msg.stamp_ns)
                elif m.topic == lf.TOPIC_VELODYNE_PACKETS:
                    w.write_velodyne_scan(
                        m.log_time_ns, msg.stamp_ns, msg.packet_stamps_ns.tolist(), msg.packets
                    )
                elif m.topic == lf.TOPIC_INS_RAW:
                    w.write_ins_raw(msg.receive_ns, msg.data, msg.protocol)
                else:
                    w.write_truth_pose(msg.stamp_ns, msg.rotation, msg.translation)
    return out


@pytest.mark.slow
def test_ins_raw_alone_gives_the_same_results(sim_cache: Path, tmp_path: Path) -> None:
    drive = sim_drive(sim_cache, "site2")
    raw_only = _without_solutions(drive, tmp_path / "raw_only.mcap")
    config = ReplayConfig(models=("rigid",), workers=0)
    a = run_replay(drive, config)
    b = run_replay(raw_only, config)
    assert (a.stats.ins_source, b.stats.ins_source) == ("/ins/solution", "/ins/raw")
    ta, tb = results_table(a.outcomes), results_table(b.outcomes)
    assert ta.height > 0
    # Identical up to the truth poses' quaternion round trip through the copied file.
    assert_frame_equal(ta, tb, check_exact=False, abs_tol=1e-12, rel_tol=0)


@pytest.mark.slow
def test_time_range_limits_the_scans(sim_cache: Path) -> None:
    from replay.reader import TimeRange

    drive = sim_drive(sim_cache, "site3")
    whole = run_replay(drive, ReplayConfig(workers=0)).stats.scans
    part = run_replay(drive, ReplayConfig(workers=0, window=TimeRange(2.0, 6.0))).stats.scans
    assert whole == 50  # 10 s at 300 RPM
    assert part == 20  # [2 s, 6 s) after the first rotation: 4 s at 5 rotations a second


def test_tree_ids_past_the_class_id_range_fail_clearly() -> None:
    from replay.rerun_log import MAX_TREE_ID, tree_class_ids

    assert tree_class_ids(MAX_TREE_ID, 3).tolist() == [65535] * 3
    with pytest.raises(ValueError, match="tree id 65536 does not fit a Rerun class id"):
        tree_class_ids(MAX_TREE_ID + 1, 3)
    with pytest.raises(ValueError, match="tree id -1"):
        tree_class_ids(-1, 3)
