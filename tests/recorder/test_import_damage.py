"""Damaged and out-of-range import input ends in one line naming the file and the field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from recorder import logformat as lf
from recorder.imports.ins_csv import InsCsvError, read_ins_csv
from recorder.imports.pcap import import_pcap
from recorder.imports.rosbag import BagError, import_rosbag
from recorder.info import drive_info
from recorder.protocols.nmea import sentence
from recorder.protocols.position import PositionPacket, PpsStatus, encode_position_packet
from recorder.reading import MCAP_MAGIC, open_drive
from recorder.writer import DriveWriter

HEADER = "time_utc_s,roll_deg,pitch_deg,yaw_deg,latitude_deg,longitude_deg,altitude_m,gps_ms_of_week,status\n"
GOOD = "1.0,0,0,0,40,-77,1,1000,3\n"


@pytest.mark.parametrize(
    ("cells", "match"),
    [
        ("9" * 22 + ",3", r"column 'gps_ms_of_week' holds 9999999999999999999999, outside \[-1, "),
        ("604800000,3", r"column 'gps_ms_of_week' holds 604800000, outside \[-1, 604799999\]"),
        ("-2,3", r"column 'gps_ms_of_week' holds -2, outside"),
        ("1000,2147483648", r"column 'status' holds 2147483648, outside \[-2147483648, 2147483647\]"),
        ("1000,-99999999999", r"column 'status' holds -99999999999, outside"),
    ],
)
def test_ins_csv_integer_cells_out_of_range_are_named(tmp_path: Path, cells: str, match: str) -> None:
    bad = tmp_path / "ins.csv"
    bad.write_text(HEADER + GOOD + "2.0,0,0,0,40,-77,1," + cells + "\n")
    with pytest.raises(InsCsvError, match=r"ins\.csv: line 3: " + match):
        read_ins_csv(bad)
    # the same through the import, before any output is written
    with pytest.raises(InsCsvError, match=match):
        import_pcap(_pcap(tmp_path, [(2368, _data_packet(0))]), tmp_path / "o.mcap", ins_csv=bad)


def test_ins_csv_cells_at_the_range_ends_are_kept(tmp_path: Path) -> None:
    ok = tmp_path / "ins.csv"
    ok.write_text(HEADER + "1.0,0,0,0,40,-77,1,604799999,2147483647\n2.0,0,0,0,40,-77,1,,-2147483648\n")
    rows = read_ins_csv(ok)
    assert [(r.solution.gps_ms_of_week, r.solution.status) for r in rows] == [
        (604_799_999, 2**31 - 1),
        (-1, -(2**31)),
    ]


def test_a_bag_of_only_the_mcap_magic_is_named(tmp_path: Path) -> None:
    bag = tmp_path / "magic.mcap"
    bag.write_bytes(MCAP_MAGIC)
    with pytest.raises(BagError, match=r"magic\.mcap: cannot open as a ROS 2 bag"):
        import_rosbag(bag, tmp_path / "o.mcap")


def test_cut_and_flipped_bags_fail_as_bag_errors(tmp_path: Path) -> None:
    """A small mcap bag (written by the recorder: ros2msg/cdr), cut and flipped: every failure a
    BagError, never a library exception."""
    src = tmp_path / "src.mcap"
    with DriveWriter(src) as w:
        for i in range(40):
            w.write_lidar_packet(10**18 + i * 1_327_000, _data_packet(i))
    raw = src.read_bytes()
    rng = np.random.default_rng(5)
    for k in range(12):
        b = bytearray(raw[: int(rng.integers(9, len(raw)))] if k % 2 else raw)
        for pos in rng.integers(0, len(b), 4).tolist():
            b[pos] ^= 0x5A
        bag = tmp_path / f"b{k}.mcap"
        bag.write_bytes(bytes(b))
        try:
            import_rosbag(bag, tmp_path / f"o{k}.mcap")
        except BagError as e:
            assert str(bag) in str(e)


def _data_packet(i: int) -> bytes:
    p = bytearray(1206)
    for b in range(12):
        p[b * 100 : b * 100 + 2] = b"\xff\xee"
        az = (i * 1200 + b * 20) % 36000
        p[b * 100 + 2 : b * 100 + 4] = az.to_bytes(2, "little")
    p[1200:1204] = (i * 1327).to_bytes(4, "little")
    p[1204:1206] = b"\x37\x22"
    return bytes(p)


def _pcap(tmp_path: Path, payloads: list[tuple[int, bytes]]) -> Path:
    import dpkt

    path = tmp_path / "c.pcap"
    with open(path, "wb") as f:
        w = dpkt.pcap.Writer(f)
        for i, (port, payload) in enumerate(payloads):
            udp = dpkt.udp.UDP(sport=port, dport=port, data=payload)
            udp.ulen = len(udp)
            ip = dpkt.ip.IP(src=b"\xc0\xa8\x01\xc9", dst=b"\xff\xff\xff\xff", p=17, data=udp)
            ip.len = len(ip)
            w.writepkt(dpkt.ethernet.Ethernet(data=ip, type=dpkt.ethernet.ETH_TYPE_IP), ts=1.6e9 + i * 0.01)
    return path


def test_garbage_position_datagrams_are_kept_as_malformed(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    garbage = [(8308, rng.integers(0, 256, 512, dtype=np.uint8).tobytes()) for _ in range(20)]
    good = encode_position_packet(
        PositionPacket(toh_us=1000, pps_status=PpsStatus.LOCKED, nmea=sentence("GPRMC,1,A").decode())
    )
    no_gps = encode_position_packet(PositionPacket(toh_us=2000, pps_status=PpsStatus.ABSENT, nmea=""))
    bad_sum = bytearray(good)
    bad_sum[210] ^= 0x01  # a character of the sentence: its checksum no longer matches
    data = _data_packet(0)
    pcap = _pcap(tmp_path, [(2368, data), *garbage, (8308, good), (8308, no_gps), (8308, bytes(bad_sum))])
    report = import_pcap(pcap, tmp_path / "d.mcap")
    assert (report.lidar_packets, report.position_packets, report.malformed) == (1, 2, 21)
    with open_drive(tmp_path / "d.mcap") as d:
        kept = [lf.decode_raw_packet(m.data).data for m in d.messages([lf.TOPIC_RECORDER_MALFORMED])]
    assert kept == [p for _, p in garbage] + [bytes(bad_sum)]  # kept raw, byte for byte
    assert drive_info(tmp_path / "d.mcap").stream(lf.TOPIC_VELODYNE_POSITION).messages == 2


@pytest.mark.parametrize("where", ["status", "nmea"])
def test_position_packet_problems_name_the_offset(where: str) -> None:
    packet = bytearray(
        encode_position_packet(PositionPacket(1000, PpsStatus.LOCKED, sentence("GPGGA,1").decode()))
    )
    assert lf.check_vlp16_position_packet(bytes(packet)) is None
    if where == "status":
        packet[202] = 9
        assert lf.check_vlp16_position_packet(bytes(packet)) == "offset 202 PPS status 9 not in 0..3"
    else:
        packet[300] = 0x41  # a byte after the NUL padding
        assert "offset 2" in (lf.check_vlp16_position_packet(bytes(packet)) or "")
