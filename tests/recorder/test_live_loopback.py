"""Live recording end to end over real loopback UDP: every packet byte-identical, zero loss.

A sender subprocess replays real VLP-16 packets from a capture at the dual-return rate (1508/s)
plus OPVT frames at 50 Hz, then a burst at 20x the dual-return rate. The short version runs in
the suite; the 20-second version runs with CANOPYCORR_SLOW_TESTS=1 (and in the benchmark).
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from recorder import logformat as lf
from recorder.reading import open_drive
from recorder.sources.endpoints import parse_endpoint
from recorder.sources.loopback import ins_frame, load_capture
from recorder.sources.session import RecordConfig, RecordingSession

REPO_ROOT = Path(__file__).resolve().parents[2]


def run_loopback(tmp_path: Path, capture: Path, seconds: float, burst: int, rosbags_check) -> None:
    data, pos = load_capture(capture)
    t0_ns = time.time_ns() // 1_000_000 * 1_000_000  # INS GPS ms-of-week resolves near the receive time
    out = tmp_path / "live.mcap"
    cfg = RecordConfig(
        out,
        lidar=parse_endpoint("udp://127.0.0.1:0"),
        position=parse_endpoint("udp://127.0.0.1:0"),
        ins=parse_endpoint("udp://127.0.0.1:0"),
        site="flat",
    )
    session = RecordingSession(cfg)
    assert session.lidar is not None and session.position is not None and session.ins is not None
    runner = threading.Thread(target=session.run)
    runner.start()
    try:
        cmd = [
            sys.executable, "-m", "recorder.sources.loopback", "--capture", str(capture),
            "--lidar-port", str(session.lidar.port), "--position-port", str(session.position.port),
            "--ins-port", str(session.ins.udp_port), "--ins-t0-ns", str(t0_ns),
            "--seconds", str(seconds), "--burst-packets", str(burst),
        ]  # fmt: skip
        env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 60, env=env)
        assert proc.returncode == 0, proc.stderr
        sent = json.loads(proc.stdout)
        deadline = time.monotonic() + 10  # let the receivers take in the last datagrams
        while session.lidar.received < sent["lidar"] and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)
    finally:
        session.stop()
        runner.join(timeout=30)
    assert sent["lidar"] == int(seconds * 1508) + burst
    # the file: every packet, in order, byte-identical
    with open_drive(out) as d:
        assert d.has_summary
        packets = [p for _, s in d.decoded([lf.TOPIC_VELODYNE_PACKETS]) for p in s.packets]
        positions = [r.data for _, r in d.decoded([lf.TOPIC_VELODYNE_POSITION])]
        raw = b"".join(r.data for _, r in d.decoded([lf.TOPIC_INS_RAW]))
        sol_messages = list(d.decoded([lf.TOPIC_INS_SOLUTION]))
        sols = [s for _, s in sol_messages]
        stats = [s for _, s in d.decoded([lf.TOPIC_RECORDER_STATS])]
        meta = d.metadata()
    assert len(packets) == sent["lidar"]
    assert packets == [data[k % len(data)] for k in range(sent["lidar"])]
    assert positions == [pos[k % len(pos)] for k in range(sent["position"])]
    frames = b"".join(ins_frame(i, 50.0, t0_ns) for i in range(sent["ins_frames"]))
    assert raw == frames
    assert len(sols) == sent["ins_frames"]
    assert [s.device_time_ns for s in sols] == [t0_ns + i * 20_000_000 for i in range(len(sols))]
    assert session.ins.parser.stats.frames == sent["ins_frames"] and session.ins.rejected == 0
    final = stats[-1]
    lidar = final.stream("lidar")
    assert (lidar.received, lidar.written, lidar.malformed, lidar.dropped) == (
        sent["lidar"],
        sent["lidar"],
        0,
        0,
    )
    position = final.stream("position")
    assert (position.received, position.written, position.dropped) == (sent["position"],) * 2 + (0,)
    ins = final.stream("ins")
    assert (ins.received, ins.written, ins.malformed) == (sent["ins_frames"], sent["ins_frames"], 0)
    assert final.write_errors == 0
    assert len(stats) >= int(seconds)
    # Clock offsets (device minus host): the INS stamps (GPS time of week minus the 18 leap seconds,
    # sent from t0 on) trail the host clock by the sender's start-up delay (the first frame's receive
    # time minus t0: seconds on a loaded host), so a leap-second error (18 s) would show; the VLP-16
    # top-of-hour stamps resolve to the hour nearest the receive time, within +/-30 min.
    start_delay_s = (sol_messages[0][0].log_time_ns - t0_ns) / 1e9
    assert ins.offset_valid and abs(ins.clock_offset_s + start_delay_s) < 2.0, (
        ins.clock_offset_s,
        start_delay_s,
    )
    assert lidar.offset_valid and abs(lidar.clock_offset_s) <= 1800.0
    close_offsets = json.loads(meta[lf.METADATA_CLOSE][lf.KEY_CLOCK_OFFSETS])
    assert close_offsets["ins"]["offset_s"] == pytest.approx(ins.clock_offset_s, abs=0.5)
    assert abs(close_offsets["vlp16"]["offset_s"]) <= 1800.0
    assert json.loads(meta[lf.METADATA_RECORDING][lf.KEY_CONFIG])["ins_protocol"] == "inertiallabs"
    with open_drive(out) as d:
        assert rosbags_check(out) == d.message_counts()


def test_loopback_short_real_time_then_burst(tmp_path, veloview_pcap, rosbags_check):
    run_loopback(tmp_path, veloview_pcap, seconds=3.0, burst=15_000, rosbags_check=rosbags_check)


@pytest.mark.slow
@pytest.mark.skipif(
    os.environ.get("CANOPYCORR_SLOW_TESTS") != "1", reason="20 s real-time run: set CANOPYCORR_SLOW_TESTS=1"
)
def test_loopback_20_s_real_time_then_burst(tmp_path, veloview_pcap, rosbags_check):
    run_loopback(tmp_path, veloview_pcap, seconds=20.0, burst=60_320, rosbags_check=rosbags_check)


_SIM_SENDER = """
import json, struct, sys
from recorder.sim.drive import SensorEvent
from recorder.sim.stream import PtyTarget, UdpTarget, stream_events
pty = PtyTarget()
print(pty.name, flush=True)
lidar_port, position_port = (int(x) for x in sys.stdin.readline().split())
events = []
with open(sys.argv[1], "rb") as f:
    while head := f.read(13):
        kind, t, n = struct.unpack("<BqI", head)
        events.append(SensorEvent(("lidar", "position", "ins")[kind], t, t, f.read(n)))
split = int(sys.argv[2])
targets = {"lidar": UdpTarget(f"udp://127.0.0.1:{lidar_port}"),
           "position": UdpTarget(f"udp://127.0.0.1:{position_port}"), "ins": pty}
real_time = stream_events(events[:split], targets, rate=1.0)
burst = stream_events(events[split:], targets, rate=20.0)
sent = {k: real_time.sent.get(k, 0) + burst.sent.get(k, 0) for k in ("lidar", "position", "ins")}
dropped = {k: real_time.dropped.get(k, 0) + burst.dropped.get(k, 0) for k in ("lidar", "position", "ins")}
print(json.dumps({"sent": sent, "dropped": dropped, "burst_s": burst.wall_s}), flush=True)
sys.stdin.readline()
pty.close()
"""


def test_simulator_streams_real_time_then_a_20x_burst_into_the_recorder(tmp_path, rosbags_check, reaped):
    """The simulator's own streamer (UDP for the VLP-16, a pty for the INS) feeds a live session."""
    from recorder.sim import SimConfig, SimulatedDrive

    events = list(SimulatedDrive(SimConfig(site="flat", duration_s=5.0, seed=3, return_mode="dual")).events())
    split = next(i for i, e in enumerate(events) if e.host_time_ns - events[0].host_time_ns >= 2_000_000_000)
    kinds = {"lidar": 0, "position": 1, "ins": 2}
    blob = tmp_path / "events.bin"
    with open(blob, "wb") as f:
        for e in events:
            f.write(struct.pack("<BqI", kinds[e.kind], e.host_time_ns, len(e.payload)) + e.payload)
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    sender = reaped(
        subprocess.Popen(
            [sys.executable, "-c", _SIM_SENDER, str(blob), str(split)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
    )
    assert sender.stdin is not None and sender.stdout is not None
    pty_path = sender.stdout.readline().strip()
    cfg = RecordConfig(
        tmp_path / "sim.mcap",
        lidar=parse_endpoint("udp://127.0.0.1:0"),
        position=parse_endpoint("udp://127.0.0.1:0"),
        ins=parse_endpoint(f"pty://{pty_path}?baud=460800"),
        ins_protocol="inertiallabs",
    )
    session = RecordingSession(cfg)
    assert session.lidar is not None and session.position is not None and session.ins is not None
    runner = threading.Thread(target=session.run)
    runner.start()
    try:
        sender.stdin.write(f"{session.lidar.port} {session.position.port}\n")
        sender.stdin.flush()
        report = json.loads(sender.stdout.readline())
        want = {k: [e.payload for e in events if e.kind == k] for k in kinds}
        assert report["sent"] == {k: len(v) for k, v in want.items()} and not any(report["dropped"].values())
        end = time.monotonic() + 10
        while time.monotonic() < end and (
            session.lidar.received < len(want["lidar"]) or session.ins.solutions < len(want["ins"])
        ):
            time.sleep(0.05)
        time.sleep(0.2)
    finally:
        session.stop()
        runner.join(timeout=30)
        sender.communicate("done\n", timeout=10)
    with open_drive(cfg.out) as d:
        packets = [p for _, s in d.decoded([lf.TOPIC_VELODYNE_PACKETS]) for p in s.packets]
        positions = [r.data for _, r in d.decoded([lf.TOPIC_VELODYNE_POSITION])]
        raw = b"".join(r.data for _, r in d.decoded([lf.TOPIC_INS_RAW]))
        n_sol = sum(1 for _ in d.messages([lf.TOPIC_INS_SOLUTION]))
        final = [s for _, s in d.decoded([lf.TOPIC_RECORDER_STATS])][-1]
        counts = d.message_counts()
    assert packets == want["lidar"]  # every packet, in order, byte-identical
    assert positions == want["position"]
    assert raw == b"".join(want["ins"])
    assert n_sol == len(want["ins"])
    lidar = final.stream("lidar")
    assert (lidar.received, lidar.written, lidar.malformed, lidar.dropped) == (len(want["lidar"]),) * 2 + (
        0,
        0,
    )
    ins = final.stream("ins")
    assert (ins.written, ins.malformed, ins.disconnects) == (len(want["ins"]), 0, 0)
    assert rosbags_check(cfg.out) == counts
