"""DriveWriter: rotations, stamps, readers of the ecosystem, crash safety, write errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pytest
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader

from recorder import logformat as lf
from recorder.clock import resolve_top_of_hour
from recorder.reading import open_drive
from recorder.records import InsSolution
from recorder.writer import DriveWriter

REPO_ROOT = Path(__file__).resolve().parents[2]
RERUN = Path(sys.executable).parent / "rerun"


def solution(t_ns: int, i: int = 0) -> InsSolution:
    return InsSolution(
        t_ns,
        0.5 + 0.01 * i,
        -1.0,
        136.0,
        39.93 + 1e-6 * i,
        -77.25,
        210.0,
        (1.0, -0.9, 0.0),
        status=1,
        position_std_m=(0.02, 0.02, 0.05),
    )


def write_capture(path: Path, packets, *, with_ins: bool = True, **kw) -> DriveWriter:
    """Write a real capture's packets (and a 50 Hz INS over its span) through DriveWriter."""
    with DriveWriter(path, **kw) as w:
        t0 = packets[0].time_ns
        next_ins = t0
        i = 0
        for p in packets:
            while with_ins and next_ins <= p.time_ns:
                w.write_ins_raw(next_ins, b"$GPHDT,136.0,T*00\r\n", lf.PROTOCOL_NMEA)
                w.write_ins_solution(next_ins, solution(next_ins, i))
                next_ins += 20_000_000
                i += 1
            if p.dport == 2368:
                w.write_lidar_packet(p.time_ns, p.payload)
            else:
                w.write_position_packet(p.time_ns, p.payload)
        w.write_truth_pose(next_ins, np.eye(3), [1.0, 2.0, 3.0])
    return w


def test_rotations_keep_every_packet_in_order_with_its_receive_stamp(tmp_path, veloview_pcap, udp_reader):
    packets = udp_reader(veloview_pcap)
    data = [p for p in packets if p.dport == 2368]
    w = write_capture(tmp_path / "d.mcap", packets)
    assert w.write_errors == 0 and w.closed
    scans = []
    with open_drive(tmp_path / "d.mcap") as d:
        assert d.has_summary
        for m, scan in d.decoded([lf.TOPIC_VELODYNE_PACKETS]):
            scans.append((m, scan))
    got = [pkt for _, s in scans for pkt in s.packets]
    assert got == [p.payload for p in data]
    stamps = np.concatenate([s.packet_stamps_ns for _, s in scans])
    assert stamps.tolist() == [p.time_ns for p in data]
    assert w.rotations_written == len(scans) == w.message_counts[lf.TOPIC_VELODYNE_PACKETS]
    for k, (m, s) in enumerate(scans):
        az = [lf.vlp16_first_azimuth(p) % 36000 for p in s.packets]
        assert az == sorted(az), f"azimuth wraps inside scan {k}"
        if k > 0:
            assert az[0] < lf.vlp16_first_azimuth(scans[k - 1][1].packets[-1]) % 36000
        # log time = receive time of the last packet; header and publish = device time of the first
        assert m.log_time_ns == int(s.packet_stamps_ns[-1])
        first_dev = resolve_top_of_hour(lf.vlp16_top_of_hour_us(s.packets[0]), int(s.packet_stamps_ns[0]))
        assert s.stamp_ns == m.publish_time_ns == first_dev
    # 1200 RPM: 25 rotations in 1902 packets -> about 76 a rotation (first and last partial)
    assert 49 <= len(scans) <= 52
    assert max(len(s.packets) for _, s in scans) <= 80


def test_rosbags_and_mcap_ros2_read_every_message(tmp_path, rust_vlp16_pcap, udp_reader):
    packets = udp_reader(rust_vlp16_pcap)
    path = tmp_path / "d.mcap"
    w = write_capture(path, packets)
    total = sum(w.message_counts.values())
    n = 0
    with AnyReader([path]) as r:
        assert {c.topic for c in r.connections} == set(w.message_counts)
        for conn, _t, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            n += 1
            if conn.topic == lf.TOPIC_VELODYNE_PACKETS:
                assert all(p.data.shape == (1206,) for p in msg.packets)
            if conn.topic == lf.TOPIC_INS_SOLUTION:
                assert msg.yaw_deg == 136.0
    assert n == total
    ros2 = list(read_ros2_messages(str(path)))
    assert len(ros2) == total
    n_packets = sum(len(m.ros_msg.packets) for m in ros2 if m.channel.topic == lf.TOPIC_VELODYNE_PACKETS)
    assert n_packets == sum(1 for p in packets if p.dport == 2368) == 84


@pytest.mark.skipif(not RERUN.exists(), reason="rerun CLI not installed beside the interpreter")
def test_rerun_mcap_convert_shows_imu_and_fix(tmp_path, rust_example_pcap, udp_reader):
    import rerun.chunk as rc

    path = tmp_path / "d.mcap"
    w = write_capture(path, udp_reader(rust_example_pcap))
    rrd = tmp_path / "d.rrd"
    subprocess.run(
        [str(RERUN), "mcap", "convert", str(path), "-o", str(rrd), "--application-id", "canopycorr"],
        check=True,
        capture_output=True,
        timeout=120,
    )
    reader = rc.RrdReader(str(rrd))
    entry = reader.recordings()[0]
    assert entry.application_id == "canopycorr"
    store = reader.store(store=entry)
    paths = set(store.schema().entity_paths())
    assert {lf.TOPIC_INS_IMU, lf.TOPIC_INS_FIX} <= paths
    fix_rows = 0
    lat = []
    for ch in store.stream().filter(content=lf.TOPIC_INS_FIX).to_chunks():
        rb = ch.to_record_batch()
        cols = [c for c in rb.schema.names if c.endswith("GeoPoints:positions")]
        if cols:
            fix_rows += ch.num_rows
            lat += [v[0] for v in pc.list_flatten(rb.column(cols[0])).to_pylist()]
    assert fix_rows == w.message_counts[lf.TOPIC_INS_FIX]
    assert lat and min(lat) >= 39.93 and max(lat) < 39.94
    imu_rows = sum(
        ch.num_rows for ch in store.stream().filter(content=lf.TOPIC_INS_IMU).to_chunks() if ch.num_rows
    )
    assert imu_rows >= w.message_counts[lf.TOPIC_INS_IMU]


_CHILD = textwrap.dedent(
    """
    import sys, time
    from recorder.writer import DriveWriter
    from recorder.records import InsSolution
    w = DriveWriter(sys.argv[1], flush_interval_s=0.2)
    flushes = w.flush_count
    i = 0
    while True:
        w.write_ins_solution(i + 1, InsSolution(i + 1, 0.0, 0.0, float(i % 360), 40.0, -77.0, 200.0))
        if w.flush_count != flushes:
            flushes = w.flush_count
            print(i + 1, flush=True)   # messages 1..i+1 are on disk
        i += 1
        time.sleep(0.002)
    """
)


def test_kill_9_keeps_everything_up_to_the_last_flush(tmp_path, reaped):
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    proc = reaped(
        subprocess.Popen(
            [sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE, text=True, env=env
        )
    )
    assert proc.stdout is not None
    flushed = []
    deadline = time.monotonic() + 30
    while len(flushed) < 4 and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        flushed.append(int(line))
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    assert len(flushed) == 4, "child did not report four flushes"
    with open_drive(path) as d:
        assert not d.has_summary and d.recover
        sols = [s for _, s in d.decoded([lf.TOPIC_INS_SOLUTION])]
        assert d.report.stopped_reason != "footer"
    assert len(sols) >= flushed[-1]
    assert [s.device_time_ns for s in sols] == list(range(1, len(sols) + 1))
    assert [s.yaw_deg for s in sols[:360]] == [float(i % 360) for i in range(min(360, len(sols)))]


_DISK_FULL_CHILD = textwrap.dedent(
    """
    import resource, signal, sys, json
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), int(sys.argv[2])))
    from recorder.writer import DriveWriter
    from recorder.records import InsSolution
    w = DriveWriter(sys.argv[1], flush_interval_s=1e-6, compression="none", fsync=False)
    for i in range(5000):
        w.write_ins_solution(i + 1, InsSolution(i + 1, 0.0, 0.0, 1.0, 40.0, -77.0, 200.0))
    w.close()
    print(json.dumps({"errors": w.write_errors, "last": w.last_error, "dropped": w.dropped_after_error,
                      "written": w.message_counts["/ins/solution"]}))
    """
)


def test_disk_full_is_counted_and_the_file_stays_readable(tmp_path):
    path = tmp_path / "full.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    limit = 200_000
    out = subprocess.run(
        [sys.executable, "-c", _DISK_FULL_CHILD, str(path), str(limit)],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["errors"] >= 1 and "File too large" in report["last"]
    assert report["dropped"] > 0
    assert path.stat().st_size <= limit
    with open_drive(path) as d:
        assert not d.has_summary
        sols = [s for _, s in d.decoded([lf.TOPIC_INS_SOLUTION])]
    assert 0 < len(sols) <= report["written"]
    assert [s.device_time_ns for s in sols] == list(range(1, len(sols) + 1))


def test_wrong_size_packets_are_kept_as_malformed(tmp_path):
    with DriveWriter(tmp_path / "m.mcap") as w:
        assert not w.write_lidar_packet(10, b"\xff\xee" + bytes(100))
        assert not w.write_position_packet(11, bytes(511))
    with open_drive(tmp_path / "m.mcap") as d:
        raws = [r for _, r in d.decoded([lf.TOPIC_RECORDER_MALFORMED])]
        assert lf.TOPIC_VELODYNE_PACKETS not in d.topics()
    assert [(r.protocol, len(r.data), r.receive_ns) for r in raws] == [
        (lf.PROTOCOL_VLP16_DATA, 102, 10),
        (lf.PROTOCOL_VLP16_POSITION, 511, 11),
    ]


def test_receive_gap_and_tick_close_a_rotation(tmp_path, rust_example_pcap, udp_reader):
    data = [p.payload for p in udp_reader(rust_example_pcap) if p.dport == 2368][:10]
    with DriveWriter(tmp_path / "g.mcap", max_scan_gap_s=0.5) as w:
        for k in range(5):
            w.write_lidar_packet(1_000_000_000 + k * 1_000_000, data[k])
        for k in range(5, 8):  # after a 2 s silence: a new rotation
            w.write_lidar_packet(3_000_000_000 + k * 1_000_000, data[k])
        w.tick(3_000_000_000 + 7_000_000 + 600_000_000)  # sensor silent again: tick closes it
        assert w.open_rotation_packets == 0
        w.write_lidar_packet(4_000_000_000, data[8])
    with open_drive(tmp_path / "g.mcap") as d:
        sizes = [len(s.packets) for _, s in d.decoded([lf.TOPIC_VELODYNE_PACKETS])]
    assert sizes == [5, 3, 1]


def test_metadata_records_and_close_record(tmp_path):
    meta = {
        lf.METADATA_RECORDING: {lf.KEY_SOURCE: "test", lf.KEY_SITE: "site3"},
        lf.METADATA_MOUNT: {lf.KEY_NOZZLE_DISTANCES_M: "[2.44, 4.88, 7.32]"},
    }
    with DriveWriter(tmp_path / "x.mcap", metadata=meta) as w:
        w.write_ins_solution(5_000, solution(5_000))
    with open_drive(tmp_path / "x.mcap") as d:
        md = d.metadata()
    rec = md[lf.METADATA_RECORDING]
    assert rec[lf.KEY_LOG_FORMAT_VERSION] == lf.LOG_FORMAT_VERSION and rec[lf.KEY_SITE] == "site3"
    assert rec[lf.KEY_SOURCE] == "test" and rec[lf.KEY_SOFTWARE_VERSION]
    assert json.loads(md[lf.METADATA_MOUNT][lf.KEY_NOZZLE_DISTANCES_M]) == [2.44, 4.88, 7.32]
    close = md[lf.METADATA_CLOSE]
    assert json.loads(close[lf.KEY_MESSAGE_COUNTS]) == {
        lf.TOPIC_INS_SOLUTION: 1,
        lf.TOPIC_INS_IMU: 1,
        lf.TOPIC_INS_FIX: 1,
    }
    assert json.loads(close[lf.KEY_CLOCK_OFFSETS])["ins"]["offset_s"] == 0.0
    assert close[lf.KEY_WRITE_ERRORS] == "0"


def test_bad_arguments_are_named(tmp_path):
    with pytest.raises(ValueError, match="compression 'gzip'"):
        DriveWriter(tmp_path / "a.mcap", compression="gzip")
    with (
        DriveWriter(tmp_path / "b.mcap") as w,
        pytest.raises(TypeError, match=r"values of \['n'\] are not str"),
    ):
        w.add_metadata("x", {"n": 3})  # type: ignore[dict-item]


def test_cut_azimuth_and_packet_cap(tmp_path, veloview_pcap, udp_reader):
    data = [p for p in udp_reader(veloview_pcap) if p.dport == 2368][:400]
    with DriveWriter(tmp_path / "c.mcap", cut_azimuth_deg=180.0) as w:
        for p in data:
            w.write_lidar_packet(p.time_ns, p.payload)
    with open_drive(tmp_path / "c.mcap") as d:
        scans = [s for _, s in d.decoded([lf.TOPIC_VELODYNE_PACKETS])]
    for s in scans[1:]:  # every scan after the first starts just past azimuth 180 deg
        assert 18000 <= lf.vlp16_first_azimuth(s.packets[0]) < 18000 + 1000
    assert [p for s in scans for p in s.packets] == [p.payload for p in data]
    with DriveWriter(tmp_path / "m.mcap", max_scan_packets=30) as w:
        for p in data:
            w.write_lidar_packet(p.time_ns, p.payload)
    with open_drive(tmp_path / "m.mcap") as d:
        sizes = [len(s.packets) for _, s in d.decoded([lf.TOPIC_VELODYNE_PACKETS])]
    assert max(sizes) == 30 and sum(sizes) == 400


def test_device_times_of_position_and_data_packets(tmp_path, rust_vlp16_pcap, udp_reader):
    from recorder.protocols.position import decode_position_packet
    from recorder.reading import packet_device_times_ns

    packets = udp_reader(rust_vlp16_pcap)
    write_capture(tmp_path / "d.mcap", packets, with_ins=False)
    with open_drive(tmp_path / "d.mcap") as d:
        positions = list(d.decoded([lf.TOPIC_VELODYNE_POSITION]))
        scans = [s for _, s in d.decoded([lf.TOPIC_VELODYNE_PACKETS])]
    assert len(positions) == 16
    for m, raw in positions:
        # the position packet's own stamp (offset 198, read by the protocol decoder) on the full UTC hour
        device = resolve_top_of_hour(decode_position_packet(raw.data).toh_us, raw.receive_ns)
        assert raw.stamp_ns == m.publish_time_ns == device
        assert m.log_time_ns == raw.receive_ns
    for s in scans:
        want = [
            resolve_top_of_hour(lf.vlp16_top_of_hour_us(p), int(rx))
            for p, rx in zip(s.packets, s.packet_stamps_ns, strict=True)
        ]
        assert packet_device_times_ns(s) == want
        assert want[0] == s.stamp_ns


def test_a_corrupt_top_of_hour_stamp_keeps_the_packet_on_its_receive_time(
    tmp_path, rust_example_pcap, udp_reader
):
    data = [p for p in udp_reader(rust_example_pcap) if p.dport == 2368][:3]
    bad = bytearray(data[0].payload)
    bad[1200:1204] = (0xFFFFFFFF).to_bytes(4, "little")  # beyond one hour of microseconds
    with DriveWriter(tmp_path / "c.mcap") as w:
        assert w.write_lidar_packet(data[0].time_ns, bytes(bad))
        for p in data[1:]:
            w.write_lidar_packet(p.time_ns, p.payload)
    with open_drive(tmp_path / "c.mcap") as d:
        ((m, scan),) = list(d.decoded([lf.TOPIC_VELODYNE_PACKETS]))
    assert scan.packets == [bytes(bad)] + [p.payload for p in data[1:]]  # kept untouched
    assert scan.stamp_ns == m.publish_time_ns == data[0].time_ns


def test_write_vlp16_validates_and_routes_each_datagram(tmp_path, rust_vlp16_pcap, udp_reader):
    packets = udp_reader(rust_vlp16_pcap)
    data = next(p for p in packets if p.dport == 2368)
    pos = next(p for p in packets if p.dport == 8308)
    bad_flag = bytearray(data.payload)
    bad_flag[300:302] = b"\x00\x00"  # block 3's flag
    with DriveWriter(tmp_path / "v.mcap") as w:
        assert w.write_vlp16(lf.PROTOCOL_VLP16_DATA, data.time_ns, data.payload) == "written"
        assert w.write_vlp16(lf.PROTOCOL_VLP16_DATA, data.time_ns + 1, bytes(bad_flag)) == "malformed"
        assert w.write_vlp16(lf.PROTOCOL_VLP16_POSITION, pos.time_ns, pos.payload) == "written"
        assert w.write_vlp16(lf.PROTOCOL_VLP16_POSITION, pos.time_ns + 1, pos.payload[:500]) == "malformed"
        with pytest.raises(ValueError, match="not a VLP-16 stream: 'nmea'"):
            w.write_vlp16(lf.PROTOCOL_NMEA, 0, b"")
    with open_drive(tmp_path / "v.mcap") as d:
        bad = [(r.protocol, r.data) for _, r in d.decoded([lf.TOPIC_RECORDER_MALFORMED])]
        counts = d.message_counts()
    assert bad == [(lf.PROTOCOL_VLP16_DATA, bytes(bad_flag)), (lf.PROTOCOL_VLP16_POSITION, pos.payload[:500])]
    assert counts[lf.TOPIC_VELODYNE_PACKETS] == counts[lf.TOPIC_VELODYNE_POSITION] == 1
