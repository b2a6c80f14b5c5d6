"""The live view of a recording: fed without waiting, drops view frames (never file data), and the
.rrd it writes holds the scan, the pose and track, the time series and the warnings."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import rerun as rr
from live_stream import StreamingSimulator, loopback_config, sent_lidar_packets, wait_for_lidar

from blueprints import paths
from recorder import logformat as lf
from recorder.reading import open_drive
from recorder.sources.observer import StatusSnapshot
from recorder.sources.session import RecordingSession
from replay import live_view as lv
from replay.cli import build_parser
from replay.cli import main as canopycorr_main
from tests.replay.replay_fixtures import rrd_entity_paths, rrd_entity_rows

SITE, SEED, SECONDS = "site2", 4, 3.0


def _packet(azimuth_cdeg: int) -> bytes:
    p = bytearray(1206)
    p[2] = azimuth_cdeg & 0xFF
    p[3] = azimuth_cdeg >> 8
    return bytes(p)


class _Held:
    """A painter stand-in that records frames and can hold the view thread on the first one."""

    def __init__(self, hold: bool) -> None:
        self.frames: list[object] = []
        self.entered = threading.Event()
        self.release = threading.Event()
        if not hold:
            self.release.set()
        self.scans = self.points = 0

    def draw(self, frame: object) -> None:
        self.entered.set()
        assert self.release.wait(timeout=30)
        self.frames.append(frame)


def _view(hold: bool, queue_frames: int, hz: float = 1e9) -> tuple[lv.LiveView, _Held]:
    rec = rr.RecordingStream(paths.LIVE_APP_ID)
    rec.memory_recording()
    view = lv.LiveView(rec, queue_frames=queue_frames, max_scans_hz=hz)
    held = _Held(hold)
    view._painter = held  # type: ignore[assignment]
    return view, held


def test_a_full_queue_drops_view_frames_and_the_caller_never_waits():
    view, held = _view(hold=True, queue_frames=2)
    try:
        status = StatusSnapshot(lf.RecorderStats(1, 0.0, 0, 0, 0), lf.RecorderStatus(1))
        view.on_status(status)
        assert held.entered.wait(timeout=10)  # the thread holds the first frame
        t0 = time.monotonic()
        for _ in range(5):
            view.on_status(status)
        assert time.monotonic() - t0 < 0.5
        c = view.counts()
        assert (c.offered, c.dropped) == (6, 3)
    finally:
        held.release.set()
        c = view.close()
    assert (c.offered, c.dropped, c.shown) == (6, 3, 3) and len(held.frames) == 3
    assert c.drop_rate == 0.5


def test_packets_are_grouped_into_rotations_at_the_azimuth_wrap_and_ins_into_batches():
    view, held = _view(hold=False, queue_frames=64)
    try:
        for i, az in enumerate((35000, 35500, 100, 200, 35990, 50)):
            view.on_lidar_packet(1000 + i, _packet(az))
        sol = lf.InsSolution(5, 0.0, 0.0, 0.0, 45.0, 7.0, 100.0)
        for i in range(lv.INS_BATCH + 3):
            view.on_ins_solution(2000 + i, sol)
        view.on_status(StatusSnapshot(lf.RecorderStats(1, 0.0, 0, 0, 0), lf.RecorderStatus(1)))
    finally:
        view.close()
    scans = [f for f in held.frames if isinstance(f, lv.ScanFrame)]
    assert [f.receive_ns for f in scans] == [(1000, 1001), (1002, 1003, 1004)]  # 50 still open
    batches = [len(f.solutions) for f in held.frames if isinstance(f, lv.InsFrame)]
    assert batches == [lv.INS_BATCH, 3]  # the rest goes before the second's status
    assert isinstance(held.frames[-1], StatusSnapshot)


def test_rotations_above_the_view_rate_are_skipped_by_receive_time():
    view, held = _view(hold=False, queue_frames=64, hz=10.0)
    try:
        for i in range(30):  # a rotation every 40 ms (two packets each) for 1.2 s: 25 a second
            t = i * 40_000_000
            view.on_lidar_packet(t, _packet(100))
            view.on_lidar_packet(t + 1, _packet(20000))
    finally:
        c = view.close()
    starts = [f.receive_ns[0] for f in held.frames if isinstance(f, lv.ScanFrame)]
    assert starts == [0, 120_000_000, 240_000_000, 360_000_000, 480_000_000, 600_000_000, 720_000_000,
                      840_000_000, 960_000_000, 1_080_000_000]  # fmt: skip
    assert (c.offered, c.dropped, c.scans_skipped) == (10, 0, 19)  # the 30th is still open


def test_bad_view_options_are_one_line(tmp_path, capsys):
    with pytest.raises(lv.LiveViewError, match="view rate 0"):
        lv.LiveView(rr.RecordingStream(paths.LIVE_APP_ID), max_scans_hz=0)
    with pytest.raises(lv.LiveViewError, match="--view-points 0"):
        lv.LiveView(rr.RecordingStream(paths.LIVE_APP_ID), points_per_scan=0)
    argv = ["record", "--out", str(tmp_path / "x.mcap"), "--lidar", "udp://127.0.0.1:0"]
    argv += ["--view-rrd", str(tmp_path / "v.rrd"), "--view-points", "0"]
    args = build_parser(["record"]).parse_args(argv)
    assert args.view_rrd == str(tmp_path / "v.rrd") and args.live_view is not None
    code = canopycorr_main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == ["canopycorr record: --view-points 0: give at least 1 point per rotation"]
    from recorder import cli as recorder_cli

    assert recorder_cli.DEFAULT_VIEW_POINTS == lv.DEFAULT_VIEW_POINTS
    code = recorder_cli.main([*argv[:5], "--spawn"])
    assert code == 2 and "needs the canopycorr command" in capsys.readouterr().err
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "v.rrd").exists()
    with pytest.raises(SystemExit):  # one view at a time
        build_parser(["record"]).parse_args(["record", "--out", "x", "--spawn", "--view-rrd", "v.rrd"])


def test_a_loopback_recording_with_the_view_keeps_every_packet_and_the_rrd_holds_the_view(tmp_path):
    out, rrd = tmp_path / "live.mcap", tmp_path / "view.rrd"
    view = lv.LiveView(lv.open_live_recording(rrd=rrd), points_per_scan=2000)
    session = RecordingSession(loopback_config(out), observers=[view])
    assert session.lidar is not None and session.position is not None and session.ins is not None
    runner = threading.Thread(target=session.run)
    runner.start()
    sim = None
    try:
        sim = StreamingSimulator.start(session, SITE, SECONDS, SEED)
        so = sim.finish(timeout_s=120)
        assert sim.process.returncode == 0, sim.stderr
        sent = sent_lidar_packets(so)
        assert sent is not None, so
        wait_for_lidar(session, sent)
        time.sleep(1.2)  # one more second: a status after the last packet
    finally:
        if sim is not None:
            sim.kill()
        session.stop()
        runner.join(timeout=30)
        counts = view.close()
    assert not runner.is_alive()
    assert session.lidar.received == sent and session.lidar.kernel_dropped == 0
    assert session.written("lidar") == session.lidar.received  # every packet in the drive
    assert session.written("position") == session.position.received

    with open_drive(out) as d:
        statuses = [lf.decode_recorder_status(m.data) for m in d.messages([lf.TOPIC_RECORDER_STATUS])]
        n_packets = sum(
            len(lf.decode_velodyne_scan(m.data).packets) for m in d.messages([lf.TOPIC_VELODYNE_PACKETS])
        )
    assert n_packets == session.lidar.received
    assert statuses and statuses[-1].satellites == 14  # the simulator's OPVT: 0x3B = 14
    assert statuses[-1].pps_status == 2 and statuses[-1].ins_status == 0
    assert 1.0 < statuses[-1].speed_mps < 2.0  # site2 drives at 4.5 km/h = 1.25 m/s
    assert statuses[-1].disk_free_bytes > 0
    assert any("lidar silent" in w for s in statuses for w in s.warnings)  # before the simulator sent

    assert counts.scans_shown >= 3 and counts.dropped == 0 and counts.offered == counts.shown
    entities = rrd_entity_paths(rrd)
    for entity in (
        paths.LIVE_SCAN,
        paths.LIVE_MAP_POSITION,
        paths.LIVE_MAP_TRACK,
        paths.LIVE_LOCAL_TRACK,
        paths.LIVE_LOCAL_VEHICLE,
        paths.LIVE_WARNINGS,
        paths.live_series("rate", "lidar"),
        paths.live_series("dropped", "position"),
        paths.live_series("malformed", "ins"),
        paths.live_series("gnss", "satellites"),
        paths.live_series("gnss", "speed_mps"),
        paths.live_series("disk", "free_gb"),
    ):
        assert entity in entities, entity
    rows, points, timelines = rrd_entity_rows(rrd, paths.LIVE_SCAN)
    assert rows == counts.scans_shown and paths.TIMELINE_CLOCK in timelines
    assert points == counts.points_shown and points <= rows * 2000
    assert np.isclose(points / rows, 2000, rtol=0.5)
