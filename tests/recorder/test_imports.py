"""Imports of the real captures keep every packet, byte for byte, counted independently."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from recorder import logformat as lf
from recorder.imports.ins_csv import InsCsvError, read_ins_csv
from recorder.imports.pcap import CaptureError, import_pcap
from recorder.imports.rosbag import BagError, import_rosbag
from recorder.reading import open_drive


def drive_packets(path: Path) -> tuple[list[tuple[int, bytes]], list[tuple[int, bytes]]]:
    """(capture ns, payload) of every data packet and every position packet in a drive."""
    data: list[tuple[int, bytes]] = []
    pos: list[tuple[int, bytes]] = []
    with open_drive(path) as d:
        for m, msg in d.decoded([lf.TOPIC_VELODYNE_PACKETS, lf.TOPIC_VELODYNE_POSITION]):
            if m.topic == lf.TOPIC_VELODYNE_PACKETS:
                data += list(zip(msg.packet_stamps_ns.tolist(), msg.packets, strict=True))
            else:
                pos.append((msg.receive_ns, msg.data))
    return data, pos


@pytest.mark.parametrize(
    ("fixture", "n_data", "n_pos", "model_source"),
    [
        ("veloview_pcap", 1902, 367, "packet interval"),
        ("rust_vlp16_pcap", 84, 16, "packet interval"),
        ("rust_example_pcap", 84, 0, "product id"),
    ],
)
def test_pcap_import_keeps_every_packet(
    request, tmp_path, udp_reader, rosbags_check, fixture, n_data, n_pos, model_source
):
    pcap = request.getfixturevalue(fixture)
    src = udp_reader(pcap)
    want_data = [(p.time_ns, p.payload) for p in src if p.dport == 2368]
    want_pos = [(p.time_ns, p.payload) for p in src if p.dport == 8308]
    assert (len(want_data), len(want_pos)) == (n_data, n_pos)
    out = tmp_path / "d.mcap"
    report = import_pcap(pcap, out)
    assert (report.lidar_packets, report.position_packets, report.malformed) == (n_data, n_pos, 0)
    assert report.model == "VLP16" and report.model_source.startswith(model_source)
    data, pos = drive_packets(out)
    assert data == want_data
    assert pos == want_pos
    with open_drive(out) as d:
        lidar = d.metadata()[lf.METADATA_LIDAR]
    assert lidar[lf.KEY_MODEL] == "VLP16" and lidar[lf.KEY_RETURN_MODE] == "strongest"
    with open_drive(out) as d:  # rosbags opens the import and deserialises every message
        assert rosbags_check(out) == d.message_counts()


def test_model_override_never_fails_on_product_id_0x21(tmp_path, rust_vlp16_pcap):
    report = import_pcap(rust_vlp16_pcap, tmp_path / "d.mcap", model="VLP16")
    assert report.model_source == "override" and report.product_id == 0x21
    assert report.notes == ["product id 0x21 in the packets; model VLP16 forced"]
    with open_drive(tmp_path / "d.mcap") as d:
        assert d.metadata()[lf.METADATA_LIDAR]["product_id"] == "0x21"
    with pytest.raises(ValueError, match="--model 'VLP99'"):
        import_pcap(rust_vlp16_pcap, tmp_path / "e.mcap", model="VLP99")


def test_pcap_import_with_ins_csv(tmp_path, rust_example_pcap, udp_reader):
    t0 = udp_reader(rust_example_pcap)[0].time_ns
    csv = tmp_path / "ins.csv"
    rows = ["time_utc_ns,roll_deg,pitch_deg,yaw_deg,latitude_deg,longitude_deg,altitude_m,yaw_std_deg,status"]
    for i in range(6):
        rows.append(f"{t0 + i * 20_000_000},{0.1 * i},-1.5,136.0,39.93,-77.25,210.5,,{i % 2}")
    csv.write_text("\n".join(rows) + "\n")
    report = import_pcap(rust_example_pcap, tmp_path / "d.mcap", ins_csv=csv)
    assert report.ins_solutions == 6
    with open_drive(tmp_path / "d.mcap") as d:
        sols = [(m.log_time_ns, s) for m, s in d.decoded([lf.TOPIC_INS_SOLUTION])]
        counts = d.message_counts()
    assert [t for t, _ in sols] == [t0 + i * 20_000_000 for i in range(6)]
    assert [s.roll_deg for _, s in sols] == [0.1 * i for i in range(6)]
    assert [s.status for _, s in sols] == [0, 1, 0, 1, 0, 1]
    assert all(math.isnan(s.yaw_std_deg) for _, s in sols)
    assert counts[lf.TOPIC_INS_IMU] == counts[lf.TOPIC_INS_FIX] == 6


def test_ins_csv_errors_name_line_and_column(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text(
        "time_utc_s,roll_deg,pitch_deg,yaw_deg,latitude_deg,longitude_deg,altitude_m\n1.0,0,0,0,40,-77,x\n"
    )
    with pytest.raises(InsCsvError, match=r"bad.csv: line 2: column 'altitude_m' holds 'x'"):
        read_ins_csv(bad)
    bad.write_text("roll_deg,pitch_deg\n")
    with pytest.raises(InsCsvError, match=r"line 1: missing column.*time_utc_s or time_utc_ns, yaw_deg"):
        read_ins_csv(bad)
    header = (
        "time_utc_s,roll_deg,pitch_deg,yaw_deg,latitude_deg,longitude_deg,altitude_m,receive_time_utc_s\n"
    )
    for row, match in [
        ("inf,0,0,0,40,-77,1,", r"line 3: column 'time_utc_s' holds inf, not a finite"),
        ("1e12,0,0,0,40,-77,1,", r"line 3: device time 1000000000000000000000 ns is outside 1970..2038"),
        ("1.0,0,0,0,40,-77,1,-5", r"line 3: column 'receive_time_utc_s' holds -5.0, outside"),
        ("1.0,0,91,0,40,-77,1,", r"line 3: column 'pitch_deg' holds 91.0, outside \[-90.0, 90.0\]"),
        ("1.0,0,0,0,40,-181,1,", r"line 3: column 'longitude_deg' holds -181.0, outside"),
        ("1.0,nan,0,0,40,-77,1,", r"line 3: column 'roll_deg' holds nan, not a finite number"),
    ]:
        bad.write_text(header + "1.0,0,0,0,40,-77,1,\n" + row + "\n")
        with pytest.raises(InsCsvError, match=match):
            read_ins_csv(bad)


def test_pcap_errors_are_named(tmp_path):
    with pytest.raises(CaptureError, match="no such file"):
        import_pcap(tmp_path / "none.pcap", tmp_path / "o.mcap")
    junk = tmp_path / "junk.pcap"
    junk.write_bytes(b"not a capture at all" * 10)
    with pytest.raises(CaptureError, match=r"junk\.pcap: not a pcap"):
        import_pcap(junk, tmp_path / "o.mcap")


def _bag_scans(bag: Path) -> list[tuple[int, int, list[int], list[bytes]]]:
    """The bag's own scans read with rosbags directly: (bag time, header stamp, stamps, packets)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(lf.MSGDEF_VELODYNE_SCAN, lf.SCHEMA_VELODYNE_SCAN))
    out = []
    with AnyReader([bag], default_typestore=store) as r:
        for conn, t, raw in r.messages():
            m = r.deserialize(raw, conn.msgtype)
            stamps = [p.stamp.sec * 10**9 + p.stamp.nanosec for p in m.packets]
            h = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            out.append((t, h, stamps, [np.asarray(p.data).tobytes() for p in m.packets]))
    return out


def test_rosbag_import_keeps_every_scan_and_packet(tmp_path, nebula_bag, rosbags_check):
    want = _bag_scans(nebula_bag)
    assert len(want) == 4 and sum(len(s[3]) for s in want) == 603
    out = tmp_path / "bag.mcap"
    report = import_rosbag(nebula_bag, out)
    assert (report.scans_read, report.lidar_packets, report.rotations) == (4, 603, 4)
    with open_drive(out) as d:
        got = [(m.log_time_ns, s.stamp_ns, s.packet_stamps_ns.tolist(), s.packets) for m, s in d.decoded()]
    assert got == want
    assert {p[1205] for s in want for p in s[3]} == {0x22} and {p[1204] for s in want for p in s[3]} == {0x39}
    assert rosbags_check(out) == {lf.TOPIC_VELODYNE_PACKETS: 4}


def test_rosbag_resplit_and_mcap_bag_with_ins(tmp_path, nebula_bag, rust_example_pcap):
    resplit = tmp_path / "re.mcap"
    import_rosbag(nebula_bag, resplit, resplit=True)
    data, _ = drive_packets(resplit)
    want = [(t, p) for s in _bag_scans(nebula_bag) for t, p in zip(s[2], s[3], strict=True)]
    assert data == want
    # a drive of ours is itself an mcap ROS 2 bag: Imu + NavSatFix come back as solutions
    src = tmp_path / "src.mcap"
    import_pcap(rust_example_pcap, src)
    from recorder.records import InsSolution
    from recorder.writer import DriveWriter

    with DriveWriter(tmp_path / "ins.mcap") as w:
        for i in range(5):
            w.write_ins_solution(
                10**18 + i, InsSolution(10**18 + i, 1.0, -2.0, 136.0 + i, 39.9, -77.2, 200.0)
            )
        w.write_lidar_packet(10**18 + 10, data[0][1])
    report = import_rosbag(tmp_path / "ins.mcap", tmp_path / "back.mcap")
    assert (report.imu_messages, report.fix_messages, report.ins_solutions) == (5, 5, 5)
    with open_drive(tmp_path / "back.mcap") as d:
        sols = [s for _, s in d.decoded([lf.TOPIC_INS_SOLUTION])]
    assert [round(s.yaw_deg, 9) for s in sols] == [136.0 + i for i in range(5)]
    assert all(abs(s.roll_deg - 1.0) < 1e-9 and abs(s.pitch_deg + 2.0) < 1e-9 for s in sols)
    assert math.isnan(sols[0].latitude_deg) and sols[1].latitude_deg == 39.9  # fix follows imu at equal time


def test_bag_errors_are_named(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        import_rosbag(tmp_path / "none", tmp_path / "o.mcap")
    from recorder.records import InsSolution
    from recorder.writer import DriveWriter

    with DriveWriter(tmp_path / "ins_only.mcap") as w:
        w.write_ins_solution(10**18, InsSolution(10**18, 0.0, 0.0, 0.0, 40.0, -77.0, 1.0))
    with pytest.raises(BagError, match=r"no velodyne_msgs/msg/VelodyneScan topic \(found: /ins/fix"):
        import_rosbag(tmp_path / "ins_only.mcap", tmp_path / "o.mcap")


def test_pcapng_capture_imports_the_same(tmp_path, rust_vlp16_pcap, udp_reader):
    import dpkt

    src = udp_reader(rust_vlp16_pcap)
    ng = tmp_path / "c.pcapng"
    with open(rust_vlp16_pcap, "rb") as f, open(ng, "wb") as g:
        w = dpkt.pcapng.Writer(g)
        for ts, buf in dpkt.pcap.Reader(f):
            w.writepkt(buf, ts=ts)
    report = import_pcap(ng, tmp_path / "ng.mcap")
    assert (report.lidar_packets, report.position_packets) == (84, 16)
    data, pos = drive_packets(tmp_path / "ng.mcap")
    assert [p for _, p in data] == [p.payload for p in src if p.dport == 2368]
    assert [p for _, p in pos] == [p.payload for p in src if p.dport == 8308]


def test_datagrams_on_other_ports_are_reported(tmp_path, rust_vlp16_pcap):
    report = import_pcap(rust_vlp16_pcap, tmp_path / "d.mcap", lidar_port=9999)
    assert (report.lidar_packets, report.position_packets, report.other_packets) == (0, 16, 84)
    assert report.notes == [
        "84 UDP datagrams on other ports ignored: 2368 (84); data port 9999, position port 8308"
    ]


def _bag(path: Path, packet: bytes, topic: str, schema: str, messages: list[bytes]) -> None:
    """An MCAP ROS 2 bag: one VelodyneScan, then ``messages`` (CDR) on ``topic`` 20 ms apart."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile=lf.PROFILE)
        ids = {}
        for name, sch in ((lf.TOPIC_VELODYNE_PACKETS, lf.SCHEMA_VELODYNE_SCAN), (topic, schema)):
            sid = w.register_schema(sch, lf.SCHEMA_ENCODING, lf.MSGDEFS[sch].encode())
            ids[name] = w.register_channel(name, lf.MESSAGE_ENCODING, sid)
        t0 = 10**18
        w.add_message(ids[lf.TOPIC_VELODYNE_PACKETS], t0, lf.encode_velodyne_scan(t0, [t0], [packet]), t0)
        for i, data in enumerate(messages):
            t = t0 + (i + 1) * 20_000_000
            w.add_message(ids[topic], t, data, t)
        w.finish()


def _bag_with_imu(path: Path, packet: bytes, orientations: list[tuple[tuple[float, ...], float]]) -> None:
    """A bag with Imu messages (quaternion xyzw, orientation covariance[0]), stamps from 1e18 + 20 ms."""
    msgs = [
        lf.encode_imu(10**18 + (i + 1) * 20_000_000, q, orientation_covariance=(c0,) + (0.0,) * 8)
        for i, (q, c0) in enumerate(orientations)
    ]
    _bag(path, packet, "/imu", lf.SCHEMA_IMU, msgs)


def test_bag_imu_orientation_unknown_or_invalid(tmp_path, rust_example_pcap, udp_reader):
    packet = next(p.payload for p in udp_reader(rust_example_pcap) if p.dport == 2368)
    half = math.sqrt(0.5)
    ok = tmp_path / "ok.mcap"
    # heading east (yaw 90: R_world_body = identity) and an orientation flagged unknown (REP 145)
    _bag_with_imu(
        ok, packet, [((0.0, 0.0, 0.0, 1.0), 0.0), ((0.0, 0.0, half, half), 0.0), ((0.0,) * 4, -1.0)]
    )
    report = import_rosbag(ok, tmp_path / "ok_out.mcap")
    assert report.imu_messages == report.ins_solutions == 3
    with open_drive(tmp_path / "ok_out.mcap") as d:
        sols = [s for _, s in d.decoded([lf.TOPIC_INS_SOLUTION])]
    assert sols[0].yaw_deg == pytest.approx(90.0) and sols[1].yaw_deg == pytest.approx(0.0, abs=1e-9)
    assert all(math.isnan(a) for a in (sols[2].roll_deg, sols[2].pitch_deg, sols[2].yaw_deg))
    bad = tmp_path / "bad.mcap"
    _bag_with_imu(bad, packet, [((0.0, 0.0, 0.0, 1.0), 0.0), ((0.0,) * 4, 0.0)])
    with pytest.raises(BagError, match=r"bad\.mcap: /imu message 2: orientation .* is not a unit quaternion"):
        import_rosbag(bad, tmp_path / "bad_out.mcap")


def test_bag_with_navsatfix_only_gives_solutions_without_attitude(
    tmp_path, rust_example_pcap, udp_reader, rosbags_check
):
    packet = next(p.payload for p in udp_reader(rust_example_pcap) if p.dport == 2368)
    bag = tmp_path / "fix.mcap"
    fixes = [
        lf.encode_navsatfix(10**18 + (i + 1) * 20_000_000, 39.93 + 1e-6 * i, -77.25, 210.0) for i in range(4)
    ]
    _bag(bag, packet, "/fix", lf.SCHEMA_NAVSATFIX, fixes)
    out = tmp_path / "out.mcap"
    report = import_rosbag(bag, out)
    assert (report.fix_messages, report.imu_messages, report.ins_solutions) == (4, 0, 4)
    with open_drive(out) as d:
        sols = [s for _, s in d.decoded([lf.TOPIC_INS_SOLUTION])]
        imus = [m for _, m in d.decoded([lf.TOPIC_INS_IMU])]
        assert d.metadata()[lf.METADATA_INS][lf.KEY_PROTOCOL] == "ros2 sensor_msgs"
    assert [s.latitude_deg for s in sols] == [39.93 + 1e-6 * i for i in range(4)]
    assert all(math.isnan(s.yaw_deg) for s in sols)
    assert all(m.orientation_covariance[0] == -1.0 for m in imus)  # REP 145: orientation unknown
    assert rosbags_check(out)[lf.TOPIC_INS_IMU] == 4
