"""``canopycorr info``: counts, rates, gaps, offsets, clean or not."""

from __future__ import annotations

import shutil

import pytest

from recorder import logformat as lf
from recorder.imports.pcap import import_pcap
from recorder.info import drive_info, format_info
from recorder.records import InsSolution
from recorder.writer import DriveWriter


def test_info_of_a_real_capture(tmp_path, veloview_pcap):
    out = tmp_path / "d.mcap"
    import_pcap(veloview_pcap, out)
    info = drive_info(out)
    assert info.closed_cleanly and info.read_stopped == "footer"
    lidar = info.stream(lf.TOPIC_VELODYNE_PACKETS)
    assert lidar.items == 1902 and lidar.gaps == 0 and lidar.missing_estimate == 0
    assert 740 < lidar.rate_hz < 770  # single return: one packet per 1327 us
    pos = info.stream(lf.TOPIC_VELODYNE_POSITION)
    assert pos.messages == 367
    # this unit's clock is free-running: about 1430 s behind the capture clock (sensors.md)
    assert lidar.clock_offset_s == pytest.approx(-1430.6, abs=0.5)
    assert 2.4 < info.duration_s < 2.6
    text = format_info(info)
    assert "closed cleanly: yes" in text and "/velodyne_packets" in text and "1902" in text
    assert "lidar model VLP16" in text


def test_info_counts_gaps_and_reads_a_file_without_summary(tmp_path, rust_example_pcap, udp_reader):
    data = [p for p in udp_reader(rust_example_pcap) if p.dport == 2368]
    out = tmp_path / "g.mcap"
    with DriveWriter(out, chunk_size=4096) as w:
        for i, p in enumerate(data):
            if 40 <= i < 50:
                continue  # ten packets lost
            w.write_lidar_packet(p.time_ns, p.payload)
        for k in range(100):
            if 30 <= k < 35:
                continue
            t = data[0].time_ns + k * 1_000_000
            w.write_ins_solution(t, InsSolution(t + 5_000, 0.0, 0.0, 0.0, 40.0, -77.0, 1.0))
    info = drive_info(out)
    lidar = info.stream(lf.TOPIC_VELODYNE_PACKETS)
    assert (lidar.items, lidar.gaps, lidar.missing_estimate) == (74, 1, 10)
    ins = info.stream(lf.TOPIC_INS_SOLUTION)
    assert (ins.messages, ins.gaps, ins.missing_estimate) == (95, 1, 5)
    assert ins.clock_offset_s == pytest.approx(5e-6)
    assert ins.max_gap_s == pytest.approx(0.006)
    cut = tmp_path / "cut.mcap"
    shutil.copy(out, cut)
    with open(cut, "r+b") as f:
        f.truncate(out.stat().st_size // 2)
    info2 = drive_info(cut)
    assert not info2.closed_cleanly
    assert f"of {out.stat().st_size // 2} bytes (the last complete record)" in info2.read_stopped
    assert 0 < info2.stream(lf.TOPIC_VELODYNE_PACKETS).items < 74
    assert "NO, read in recover mode" in format_info(info2)
