"""Live sources: endpoints, source filter, malformed packets, a pty INS that vanishes, clean stops."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from recorder import logformat as lf
from recorder.clock import HostClock
from recorder.reading import open_drive
from recorder.sources.endpoints import EndpointError, parse_endpoint
from recorder.sources.loopback import ins_frame, load_capture
from recorder.sources.session import RecordConfig, RecordingSession
from recorder.sources.udp import UdpReceiver

REPO_ROOT = Path(__file__).resolve().parents[2]


def wait_for(cond, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def test_endpoints_parse_and_name_errors():
    ep = parse_endpoint("serial:///dev/ttyUSB0?baud=460800")
    assert (ep.scheme, ep.path, ep.baud) == ("serial", "/dev/ttyUSB0", 460800)
    ep = parse_endpoint("udp://0.0.0.0:2368?source=192.168.1.201")
    assert (ep.host, ep.port, ep.source) == ("0.0.0.0", 2368, "192.168.1.201")
    assert parse_endpoint("udp://:8308").host == "0.0.0.0"
    assert parse_endpoint("tcp://10.0.0.5:23").port == 23
    assert parse_endpoint("pty:///dev/pts/7").baud == 460800
    with pytest.raises(EndpointError, match="scheme 'http' not one of"):
        parse_endpoint("http://x:1")
    with pytest.raises(EndpointError, match="baud 'fast' is not an integer"):
        parse_endpoint("serial:///dev/ttyS0?baud=fast")
    with pytest.raises(EndpointError, match="no port"):
        parse_endpoint("udp://127.0.0.1")
    with pytest.raises(EndpointError, match="unknown option"):
        parse_endpoint("udp://127.0.0.1:5?rate=3")
    with pytest.raises(EndpointError, match="source 'lidar' is not an IPv4 address"):
        parse_endpoint("udp://0.0.0.0:2368?source=lidar")  # would silently filter out every packet


def test_source_filter_accepts_only_the_sensor_address():
    got: list[bytes] = []
    rx = UdpReceiver(
        "lidar", parse_endpoint("udp://127.0.0.1:0?source=127.0.0.2"), lambda t, d: got.append(d), HostClock()
    )
    rx.start()
    try:
        assert rx.rcvbuf >= 1 << 20
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sensor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sensor.bind(("127.0.0.2", 0))
        for i in range(5):
            other.sendto(b"x%d" % i, ("127.0.0.1", rx.port))
            sensor.sendto(b"s%d" % i, ("127.0.0.1", rx.port))
        assert wait_for(lambda: rx.received + rx.filtered == 10)
        assert got == [b"s%d" % i for i in range(5)] and rx.filtered == 5
    finally:
        rx.stop()


def test_malformed_packets_counted_kept_and_never_a_crash(tmp_path, rust_example_pcap, rosbags_check):
    data, _ = load_capture(rust_example_pcap)
    cfg = RecordConfig(
        tmp_path / "m.mcap",
        lidar=parse_endpoint("udp://127.0.0.1:0"),
        position=parse_endpoint("udp://127.0.0.1:0"),
    )
    session = RecordingSession(cfg)
    assert session.lidar is not None and session.position is not None
    runner = threading.Thread(target=session.run)
    runner.start()
    bad_flag = bytearray(data[1])
    bad_flag[500:502] = b"\x00\x00"
    sends = [data[0], data[1][:600], bytes(bad_flag), b"", data[2]]
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for p in sends:
        s.sendto(p, ("127.0.0.1", session.lidar.port))
    s.sendto(bytes(100), ("127.0.0.1", session.position.port))
    assert wait_for(lambda: session.lidar.received == 5 and session.position.received == 1)
    session.stop()
    runner.join(10)
    with open_drive(cfg.out) as d:
        good = [p for _, sc in d.decoded([lf.TOPIC_VELODYNE_PACKETS]) for p in sc.packets]
        bad = [(r.protocol, r.data) for _, r in d.decoded([lf.TOPIC_RECORDER_MALFORMED])]
        final = [st for _, st in d.decoded([lf.TOPIC_RECORDER_STATS])][-1]
    assert good == [data[0], data[2]]
    # the two sockets are read by two threads: order within each stream, not across them
    assert [d for p, d in bad if p == lf.PROTOCOL_VLP16_DATA] == [data[1][:600], bytes(bad_flag), b""]
    assert [d for p, d in bad if p == lf.PROTOCOL_VLP16_POSITION] == [bytes(100)]
    assert len(bad) == 4
    lidar = final.stream("lidar")
    assert (lidar.received, lidar.written, lidar.malformed) == (5, 2, 3)
    assert final.stream("position").malformed == 1
    counts = rosbags_check(cfg.out)
    assert counts[lf.TOPIC_RECORDER_MALFORMED] == 4 and counts[lf.TOPIC_RECORDER_STATS] >= 1


def test_pty_ins_that_vanishes_is_counted_and_lidar_keeps_recording(tmp_path, rust_example_pcap):
    data, _ = load_capture(rust_example_pcap)
    master, slave = os.openpty()
    path = os.ttyname(slave)
    cfg = RecordConfig(
        tmp_path / "p.mcap",
        lidar=parse_endpoint("udp://127.0.0.1:0"),
        ins=parse_endpoint(f"pty://{path}?baud=460800"),
        ins_protocol="inertiallabs",
    )
    session = RecordingSession(cfg)
    os.close(slave)
    assert session.lidar is not None and session.ins is not None and session.ins.connected
    runner = threading.Thread(target=session.run)
    runner.start()
    t0 = time.time_ns() // 1_000_000 * 1_000_000
    frames = [ins_frame(i, 50.0, t0) for i in range(20)]
    corrupt = bytearray(frames[5])
    corrupt[-1] ^= 0xFF  # bad checksum
    stream = b"".join(frames[:5]) + bytes(corrupt) + b"".join(frames[6:])
    for k in range(0, len(stream), 37):  # arbitrary chunking, as a UART delivers it
        os.write(master, stream[k : k + 37])
    assert wait_for(lambda: session.ins.solutions == 19)
    os.close(master)  # the device vanishes
    assert wait_for(lambda: session.ins.disconnects >= 1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for p in data[:10]:
        s.sendto(p, ("127.0.0.1", session.lidar.port))
    assert wait_for(lambda: session.lidar.received == 10)
    session.stop()
    runner.join(10)
    with open_drive(cfg.out) as d:
        packets = [p for _, sc in d.decoded([lf.TOPIC_VELODYNE_PACKETS]) for p in sc.packets]
        raw = b"".join(r.data for _, r in d.decoded([lf.TOPIC_INS_RAW]))
        sols = [s for _, s in d.decoded([lf.TOPIC_INS_SOLUTION])]
        final = [st for _, st in d.decoded([lf.TOPIC_RECORDER_STATS])][-1]
    assert packets == data[:10]
    assert raw == stream  # every byte as received, the corrupt frame included
    assert len(sols) == 19 and sols[5].device_time_ns == t0 + 6 * 20_000_000
    ins = final.stream("ins")
    assert (ins.received, ins.written, ins.malformed) == (19, 19, 1)
    assert ins.disconnects >= 1


def test_duration_stops_the_session_by_itself(tmp_path):
    cfg = RecordConfig(tmp_path / "d.mcap", lidar=parse_endpoint("udp://127.0.0.1:0"), duration_s=0.3)
    report = RecordingSession(cfg).run()
    assert 0.3 <= report.seconds < 3.0
    with open_drive(cfg.out) as d:
        assert d.has_summary
        assert d.metadata()[lf.METADATA_RECORDING][lf.KEY_SOURCE] == "live"


def test_sigterm_finishes_the_file_cleanly(tmp_path, reaped):
    out = tmp_path / "sig.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    cmd = [sys.executable, "-m", "recorder.cli", "record", "--out", str(out), "--lidar", "udp://127.0.0.1:0"]
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}
    proc = reaped(subprocess.Popen([*cmd, "--quiet"], **pipes, env=env))
    assert wait_for(lambda: out.exists() and out.stat().st_size > 0, timeout=20)
    time.sleep(1.5)  # at least one stats message
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 0, stderr
    assert "wrote" in stdout and "lidar" in stdout
    with open_drive(out) as d:
        assert d.has_summary
        assert d.message_counts()[lf.TOPIC_RECORDER_STATS] >= 1


def test_kill_9_of_a_live_recording_keeps_everything_up_to_the_last_flush(
    tmp_path, free_udp_port, rust_example_pcap, reaped
):
    data, _ = load_capture(rust_example_pcap)
    port = free_udp_port
    out = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    cmd = [
        sys.executable,
        "-m",
        "recorder.cli",
        "record",
        "--out",
        str(out),
        "--lidar",
        f"udp://127.0.0.1:{port}",
    ]
    proc = reaped(subprocess.Popen([*cmd, "--no-position", "--quiet"], env=env))
    assert wait_for(lambda: out.exists() and out.stat().st_size > 0, timeout=20)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent_at: list[float] = []
    start = time.monotonic()
    # About 750 packets/s for 3 s; on a loaded host the sender itself is slower, so it also goes on
    # until 1,200 packets are out (bounded at 60 s): the count below is about the recorder, not it.
    while (len(sent_at) < 1200 or time.monotonic() - start < 3.0) and time.monotonic() - start < 60.0:
        k = len(sent_at)
        s.sendto(data[k % len(data)], ("127.0.0.1", port))
        sent_at.append(time.monotonic())
        time.sleep(0.0013)
    killed_at = time.monotonic()
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    with open_drive(out) as d:
        assert not d.has_summary
        got = [p for _, sc in d.decoded([lf.TOPIC_VELODYNE_PACKETS]) for p in sc.packets]
    assert got == [data[k % len(data)] for k in range(len(got))]  # a prefix, byte-identical
    # flushes come at least once a second; the open rotation (<= 0.1 s here) is the rest
    must_have = sum(1 for t in sent_at if t < killed_at - 1.5)
    assert must_have > 500 and len(got) >= must_have


def test_tcp_nmea_ins_reconnects_after_the_peer_goes_away(tmp_path):
    from recorder.protocols.nmea import encode_gpgga, encode_gprmc, encode_pashr

    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(2)
    server.settimeout(10)
    port = server.getsockname()[1]
    t0 = time.time_ns() // 1_000_000_000 * 1_000_000_000

    def epoch(i: int) -> bytes:
        t = t0 + i * 100_000_000
        return (
            encode_gprmc(t, 39.93, -77.25, 1.25, 136.0)
            + encode_pashr(t, 136.0 + i, 0.5, -1.0)
            + encode_gpgga(t, 39.93, -77.25, 210.0)
        )

    cfg = RecordConfig(
        tmp_path / "t.mcap", ins=parse_endpoint(f"tcp://127.0.0.1:{port}"), ins_protocol="nmea"
    )
    session = RecordingSession(cfg)
    assert session.ins is not None
    runner = threading.Thread(target=session.run)
    runner.start()
    try:
        conn, _ = server.accept()
        conn.sendall(b"".join(epoch(i) for i in range(5)))
        assert wait_for(lambda: session.ins.solutions == 5)
        conn.close()  # the peer goes away ...
        assert wait_for(lambda: session.ins.disconnects == 1)
        conn, _ = server.accept()  # ... and the reader reconnects
        conn.sendall(b"".join(epoch(i) for i in range(5, 8)) + b"$GPHDT,136.0,T*00\r\n")
        assert wait_for(lambda: session.ins.solutions == 8 and session.ins.rejected == 1)
        conn.close()
    finally:
        session.stop()
        runner.join(10)
        server.close()
    with open_drive(cfg.out) as d:
        sols = [s for _, s in d.decoded([lf.TOPIC_INS_SOLUTION])]
        raws = [r for _, r in d.decoded([lf.TOPIC_INS_RAW])]
    assert [round(s.yaw_deg, 2) for s in sols] == [136.0 + i for i in range(8)]
    assert [s.device_time_ns for s in sols] == [t0 + i * 100_000_000 for i in range(8)]
    assert all(r.protocol == "nmea" for r in raws)
    assert b"".join(r.data for r in raws).count(b"$PASHR") == 8


def _limit_file_size(limit: int) -> None:
    """In the child: files larger than ``limit`` bytes fail with EFBIG, as on a full disk."""
    import resource

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def test_disk_full_during_a_live_recording_is_reported_and_the_file_stays_readable(
    tmp_path, free_udp_port, rust_example_pcap, reaped
):
    data, _ = load_capture(rust_example_pcap)
    port = free_udp_port
    out = tmp_path / "full.mcap"
    limit = 60_000
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    cmd = [sys.executable, "-m", "recorder.cli", "record", "--out", str(out)]
    proc = reaped(
        subprocess.Popen(
            [*cmd, "--lidar", f"udp://127.0.0.1:{port}", "--no-position", "--quiet", "--compression", "none"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            preexec_fn=lambda: _limit_file_size(limit),
        )
    )
    assert wait_for(lambda: out.exists() and out.stat().st_size > 0, timeout=20)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for k in range(20):  # ~24 kB: fits, and the once-a-second flush puts it on disk
        s.sendto(data[k % len(data)], ("127.0.0.1", port))
    time.sleep(2.0)
    for k in range(20, 620):  # ~720 kB more against a 60 kB file limit
        s.sendto(data[k % len(data)], ("127.0.0.1", port))
        time.sleep(0.002)
    time.sleep(0.3)  # the next flush (or the close) meets the limit
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 1, (stdout, stderr)  # reported in the exit code, not a crash
    assert "Traceback" not in stderr
    assert "WRITE ERRORS" in stdout and "File too large" in stdout
    assert "readable up to the last flush" in stdout
    assert out.stat().st_size <= limit
    with open_drive(out) as d:  # never a corrupt file: it reads back in recover mode
        assert not d.has_summary
        got = [p for _, sc in d.decoded([lf.TOPIC_VELODYNE_PACKETS]) for p in sc.packets]
        assert d.metadata()[lf.METADATA_RECORDING][lf.KEY_SOURCE] == "live"
    assert len(got) >= 20 and got == [data[k % len(data)] for k in range(len(got))]
