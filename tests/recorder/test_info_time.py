"""``canopycorr info`` on time: device and host ranges, locked clocks, disagreeing devices, no false gaps."""

from __future__ import annotations

import calendar
import struct

from recorder import logformat as lf
from recorder.clock import NS_PER_S
from recorder.devicetime import METHOD_GPRMC
from recorder.info import drive_info, format_info
from recorder.protocols import nmea
from recorder.protocols.position import PositionPacket, PpsStatus, encode_position_packet
from recorder.records import InsSolution
from recorder.writer import DriveWriter

GPS_T0 = calendar.timegm((2021, 5, 20, 14, 30, 0)) * NS_PER_S
HOST_T0 = calendar.timegm((2026, 12, 17, 9, 0, 0)) * NS_PER_S  # the laptop's clock, years off


def _position(t_ns: int) -> bytes:
    sec = t_ns // NS_PER_S * NS_PER_S
    gprmc = nmea.encode_gprmc(sec, 37.1, -121.6, 1.2, 136.0, time_decimals=0).decode("ascii")
    return encode_position_packet(
        PositionPacket(toh_us=(t_ns // 1000) % 3_600_000_000, pps_status=PpsStatus.LOCKED, nmea=gprmc)
    )


def _data(t_ns: int, k: int) -> bytes:
    pkt = bytearray(lf.VLP16_DATA_SIZE)
    for b in range(12):
        struct.pack_into("<HH", pkt, 100 * b, 0xEEFF, (k * 480 + b * 40) % 36000)
    struct.pack_into("<IBB", pkt, 1200, (t_ns // 1000) % 3_600_000_000, 0x37, 0x22)
    return bytes(pkt)


def _drive(path, ins_offset_ns: int) -> None:
    with DriveWriter(path) as w:
        for k in range(200):  # 2 s: position packets at 100 Hz, INS at 50 Hz, raw INS bytes in bursts
            t = GPS_T0 + k * 10_000_000
            rx = HOST_T0 + k * 10_000_000 + (k % 7) * 1_000_000
            w.write_position_packet(rx, _position(t))
            w.write_lidar_packet(rx + 100_000, _data(t + 1_000_000, k))
            if k % 2 == 0:
                sol = InsSolution(t + ins_offset_ns, 0.0, 0.0, 136.0, 37.1, -121.6, 50.0)
                w.write_ins_solution(rx + 2_000_000, sol)
                w.write_ins_raw(
                    HOST_T0 + (k // 20) * 200_000_000 + k, b"\xaa\x55chunk", lf.PROTOCOL_INERTIALLABS
                )


def test_info_shows_gps_time_on_a_host_years_off_and_no_false_missing(tmp_path):
    out = tmp_path / "d.mcap"
    _drive(out, 0)
    info = drive_info(out)
    pos = info.stream(lf.TOPIC_VELODYNE_POSITION)
    assert (pos.device_first_ns, pos.device_last_ns) == (GPS_T0, GPS_T0 + 199 * 10_000_000)
    assert pos.first_ns == HOST_T0 and (pos.gaps, pos.missing_estimate) == (0, 0)
    raw = info.stream(lf.TOPIC_INS_RAW)  # bursty receive times: no cadence, nothing 'missing'
    assert raw.device_first_ns is None and (raw.gaps, raw.missing_estimate) == (0, 0)
    ins = info.stream(lf.TOPIC_INS_SOLUTION)
    assert ins.device_first_ns == GPS_T0 and ins.gaps == 0
    assert (
        ins.clock_offset_s is not None
        and abs(ins.clock_offset_s - (GPS_T0 - HOST_T0 - 2_000_000) / 1e9) < 1e-9
    )
    assert not info.warnings
    text = format_info(info)
    assert "2021-05-20T14:30:00.000Z .. 2021-05-20T14:30:01.990Z" in text
    assert "2026-12-17T09:00:00.000Z" in text
    raw_line = next(
        line for line in text.splitlines() if line.strip().startswith("/ins/raw") and "RawPacket" in line
    )
    cols = raw_line.split()  # topic schema msgs items rate gaps max-gap missing offset
    assert (cols[5], cols[7], cols[8]) == ("-", "-", "-")


def test_info_warns_when_the_ins_and_a_gps_locked_lidar_disagree(tmp_path):
    out = tmp_path / "d.mcap"
    _drive(out, 3600 * NS_PER_S)  # the INS an hour away from the VLP-16's GPS time
    info = drive_info(out)
    assert len(info.warnings) == 1
    assert "ins" in info.warnings[0] and "disagree by" in info.warnings[0]
    assert info.warnings[0] in format_info(info)
    assert [c.method for c in info.clocks if c.device == "vlp16"] == [METHOD_GPRMC]
