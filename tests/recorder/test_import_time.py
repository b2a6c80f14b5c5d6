"""Imports say what is missing or misaligned: no INS, an INS CSV away from the LiDAR's time."""

from __future__ import annotations

from recorder.devicetime import NO_INS_NOTE
from recorder.imports.pcap import import_pcap

YEAR_NS = 365 * 86400 * 1_000_000_000
CSV_HEAD = "time_utc_ns,roll_deg,pitch_deg,yaw_deg,latitude_deg,longitude_deg,altitude_m"


def _csv(path, t0_ns: int, n: int) -> None:
    rows = [CSV_HEAD] + [f"{t0_ns + i * 20_000_000},0.1,-1.5,136.0,39.93,-77.25,210.5" for i in range(n)]
    path.write_text("\n".join(rows) + "\n")


def test_a_capture_without_ins_says_how_to_add_one(tmp_path, veloview_pcap):
    report = import_pcap(veloview_pcap, tmp_path / "d.mcap")
    assert NO_INS_NOTE in report.time_notes
    assert "--ins-csv" in NO_INS_NOTE and "no attitude correction" in NO_INS_NOTE


def test_an_ins_csv_years_off_is_named_with_both_ranges(tmp_path, rust_example_pcap, udp_reader):
    packets = [p for p in udp_reader(rust_example_pcap) if p.dport == 2368]
    t0 = packets[0].time_ns
    csv = tmp_path / "ins.csv"
    _csv(csv, t0 - 2 * YEAR_NS, 200)
    report = import_pcap(rust_example_pcap, tmp_path / "far.mcap", ins_csv=csv)
    notes = [n for n in report.time_notes if n.startswith("INS time")]
    assert len(notes) == 1 and "does not overlap LiDAR time" in notes[0]
    assert notes[0].count("Z ..") == 2  # both ranges, ISO UTC
    # the same INS on the capture's own time covers it: nothing said
    span_s = (packets[-1].time_ns - t0) / 1e9
    _csv(csv, t0 - 1_000_000_000, int(span_s * 50) + 120)
    report = import_pcap(rust_example_pcap, tmp_path / "near.mcap", ins_csv=csv)
    assert not [n for n in report.time_notes if n.startswith("INS time")]
