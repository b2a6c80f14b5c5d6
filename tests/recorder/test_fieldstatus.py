"""Field status: what the INS, LiDAR and disk say each second, its warnings, and its log message."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap_ros2._dynamic import serialize_dynamic

from recorder import fieldstatus as fs
from recorder import logformat as lf
from recorder.protocols import nmea
from recorder.protocols.inertiallabs import ImuExtras, encode_opvt
from recorder.protocols.position import PositionPacket, PpsStatus, encode_position_packet
from recorder.records import InsSolution

T0 = 1_700_000_000_000_000_000
SOL = InsSolution(T0, 1.0, -2.0, 90.0, 39.9, -77.2, 210.0, velocity_enu_mps=(3.0, 4.0, 0.0), status=0x0102)


def stamp(ns: int) -> dict[str, int]:
    s, n = divmod(ns, 1_000_000_000)
    return {"sec": s, "nanosec": n}


texts = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=0x2FF), max_size=30)
i32 = st.integers(min_value=-(2**31), max_value=2**31 - 1)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(min_value=0, max_value=2**31 * 10**9 - 1),
    st.sampled_from(lf.FIX_STATES),
    i32,
    i32,
    i32,
    i32,
    finite,
    st.integers(min_value=-1, max_value=2**63 - 1),
    finite,
    st.lists(texts, max_size=4),
)
def test_status_bytes_identical_to_ros2_serializer_and_round_trip(
    t, fix, ptype, sats, ins, pps, v, free, m, w
):
    status = lf.RecorderStatus(t, fix, ptype, sats, ins, pps, v, free, m, tuple(w))
    data = lf.encode_recorder_status(status)
    ref = serialize_dynamic(lf.SCHEMA_RECORDER_STATUS, lf.MSGDEFS[lf.SCHEMA_RECORDER_STATUS])[
        lf.SCHEMA_RECORDER_STATUS
    ](
        {
            "header": {"stamp": stamp(t), "frame_id": ""},
            "fix": fix,
            "position_type": ptype,
            "satellites": sats,
            "ins_status": ins,
            "pps_status": pps,
            "speed_mps": v,
            "disk_free_bytes": free,
            "disk_minutes_left": m,
            "warnings": list(w),
        }
    )
    assert data == ref
    assert lf.decode_recorder_status(data) == status
    assert lf.DECODERS[lf.SCHEMA_RECORDER_STATUS](data) == status
    assert lf.TOPIC_SCHEMAS[lf.TOPIC_RECORDER_STATUS] == lf.SCHEMA_RECORDER_STATUS


def test_unknown_values_round_trip():
    back = lf.decode_recorder_status(lf.encode_recorder_status(lf.RecorderStatus(5)))
    assert (back.fix, back.position_type, back.satellites, back.ins_status, back.pps_status) == (
        "unknown",
        -1,
        -1,
        -1,
        -1,
    )
    assert math.isnan(back.speed_mps) and math.isnan(back.disk_minutes_left) and back.warnings == ()


def test_truncated_status_names_the_field():
    data = lf.encode_recorder_status(lf.RecorderStatus(5, warnings=("lidar silent 3 s",)))
    with pytest.raises(lf.LogFormatError, match="warnings"):
        lf.decode_recorder_status(data[:-3])


@pytest.mark.parametrize(
    ("info1", "info2", "fix"),
    [
        (0x05, 0x1C, lf.FIX_RTK_FIXED),  # RTK narrow-int, solution computed
        (0x04, 0x1C, lf.FIX_RTK_FLOAT),
        (0x00, 0x0C, lf.FIX_SINGLE),  # as ArduPilot's simulator sends it
        (0x01, 0x00, lf.FIX_DGPS),
        (0x03, 0x00, lf.FIX_OTHER),
        (0x29, 0x00, lf.FIX_OTHER),  # upper nibble (iono correction) ignored, type 9
        (0x45, 0x00, lf.FIX_RTK_FIXED),
        (0x05, 0x01, lf.FIX_NONE),  # insufficient observations
        (0x05, 0x32, lf.FIX_NONE),  # not yet converged
    ],
)
def test_inertiallabs_fix_from_gnss_info(info1, info2, fix):
    assert fs.inertiallabs_fix(info1, info2) == fix


def _opvt(info1: int = 0x05, info2: int = 0x1C, sats: int = 17) -> bytes:
    return encode_opvt(SOL, ImuExtras(gnss_info1=info1, gnss_info2=info2, satellites=sats))


def test_inertiallabs_stream_split_anywhere_gives_fix_satellites_and_unit_status():
    stream = b"\x00garbage" + _opvt(sats=9) + _opvt(0x04, 0x1C, 11)
    for cut in (1, 7, 50, 99, 150, len(stream) - 1):
        p = fs._GnssParser(lf.PROTOCOL_INERTIALLABS)
        p.feed(stream[:cut])
        p.feed(stream[cut:])
        assert (p.fix, p.position_type, p.satellites, p.ins_status) == (lf.FIX_RTK_FLOAT, 4, 11, 0x0102)


def test_nmea_gga_gives_quality_and_satellites_and_no_ins_status():
    p = fs._GnssParser(lf.PROTOCOL_NMEA)
    gga = nmea.encode_gpgga(T0, 39.9, -77.2, 210.0, quality=5, satellites=12)
    p.feed(nmea.encode_pashr(T0, 90.0, 1.0, 2.0) + gga[:20])
    assert p.fix == lf.FIX_UNKNOWN and p.satellites == -1
    p.feed(gga[20:])
    assert (p.fix, p.position_type, p.satellites, p.ins_status) == (lf.FIX_RTK_FLOAT, 5, 12, -1)
    p.feed(nmea.encode_gpgga(T0, 39.9, -77.2, 210.0, quality=4, satellites=15))
    assert (p.fix, p.satellites) == (lf.FIX_RTK_FIXED, 15)
    bad = bytearray(nmea.encode_gpgga(T0, 39.9, -77.2, 210.0, quality=0, satellites=3))
    bad[-5] ^= 1  # checksum no longer matches: ignored
    p.feed(bytes(bad))
    assert (p.fix, p.satellites) == (lf.FIX_RTK_FIXED, 15)


def test_ground_speed_from_velocity_else_from_track():
    assert fs.ground_speed(None, SOL) == 5.0
    nan = (math.nan, math.nan, math.nan)
    a = InsSolution(T0, 0, 0, 0, 45.0, 7.0, 0, velocity_enu_mps=nan)
    assert math.isnan(fs.ground_speed(None, a))
    north = math.degrees(2.0 / fs.EARTH_RADIUS_M)  # 2 m north in 0.5 s
    b = InsSolution(T0 + 500_000_000, 0, 0, 0, 45.0 + north, 7.0, 0, velocity_enu_mps=nan)
    assert fs.ground_speed(a, b) == pytest.approx(4.0, rel=1e-6)
    assert math.isnan(fs.ground_speed(b, a))  # time going backwards: no speed


def _tracker(tmp_path: Path, protocol: str | None = lf.PROTOCOL_INERTIALLABS) -> fs.FieldStatusTracker:
    return fs.FieldStatusTracker(tmp_path / "d.mcap", ("lidar", "position", "ins"), protocol, 100.0)


def test_silent_streams_are_warned_after_one_second(tmp_path):
    t = _tracker(tmp_path)
    s = t.status(1, 100.9, {"lidar": 0, "position": 0, "ins": 0}, 0)
    assert s.warnings == ()
    s = t.status(2, 101.5, {"lidar": 0, "position": 0, "ins": 0}, 0)
    assert s.warnings == ("lidar silent 2 s", "position silent 2 s", "ins silent 2 s")
    s = t.status(3, 116.0, {"lidar": 10, "position": 0, "ins": 5}, 0)
    assert s.warnings == ("position silent 16 s",)
    s = t.status(4, 117.5, {"lidar": 10, "position": 1, "ins": 6}, 0)
    assert s.warnings == ("lidar silent 2 s",)


def test_rtk_and_pps_loss_are_warned_only_after_they_were_had(tmp_path):
    t = _tracker(tmp_path)
    counts = {"lidar": 1, "position": 1, "ins": 1}
    unlocked = encode_position_packet(PositionPacket(0, PpsStatus.SYNCHRONIZING, ""))
    t.on_position(unlocked)
    t.on_ins_raw(_opvt(0x00, 0x1C))
    s = t.status(1, 100.5, counts, 0)
    assert (s.fix, s.satellites, s.pps_status, s.warnings) == (lf.FIX_SINGLE, 17, 1, ())
    t.on_position(encode_position_packet(PositionPacket(0, PpsStatus.LOCKED, "")))
    t.on_ins_raw(_opvt())
    s = t.status(2, 100.6, counts, 0)
    assert (s.fix, s.pps_status, s.warnings) == (lf.FIX_RTK_FIXED, 2, ())
    t.on_position(unlocked)
    t.on_ins_raw(_opvt(0x04, 0x1C))
    s = t.status(3, 100.7, counts, 0)
    assert s.warnings == ("RTK fix lost (rtk_float)", "PPS lock lost (synchronizing)")
    assert fs.status_text(s).startswith("rtk_float 17 sat ins 0x0102 | pps synchronizing")


def test_disk_minutes_left_at_the_write_rate_and_the_warning(tmp_path, monkeypatch):
    t = _tracker(tmp_path, None)
    monkeypatch.setattr(t, "disk_free", lambda: 600_000_000)
    s = t.status(1, 100.0, {"lidar": 1}, 0)
    assert math.isnan(s.disk_minutes_left) and s.warnings == ()  # no rate yet
    s = t.status(2, 102.0, {"lidar": 2}, 2_000_000)  # 1 MB/s: 600 s = 10 min
    assert s.disk_minutes_left == pytest.approx(10.0) and s.warnings == ()
    s = t.status(3, 104.0, {"lidar": 3}, 5_000_000)  # 1.25 MB/s over the window: 8 min
    assert s.disk_minutes_left == pytest.approx(8.0)
    assert s.warnings == ("disk: 8.0 min left (0.60 GB free)",)
    assert (s.fix, s.satellites, s.ins_status, s.pps_status) == (lf.FIX_UNKNOWN, -1, -1, -1)


def test_real_disk_free_is_known(tmp_path):
    assert _tracker(tmp_path).disk_free() > 0


def test_status_line_is_one_line_warnings_first_and_cut():
    line = fs.one_line("   3.0 s", ("lidar silent 3 s",), ["lidar 0/s drop 0 bad 0", "x" * 300], width=80)
    assert len(line) == 80 and "\n" not in line and line.endswith("...")
    assert line.startswith("   3.0 s | !! lidar silent 3 s | lidar 0/s")
    assert fs.one_line("1 s", (), ["a", "", "b"]) == "1 s | a | b"


class _Raises:
    def __init__(self) -> None:
        self.statuses = 0

    def on_lidar_packet(self, receive_ns: int, payload: bytes) -> None:
        raise RuntimeError("viewer gone")

    def on_ins_solution(self, receive_ns: int, solution: InsSolution) -> None:
        pass

    def on_status(self, snapshot) -> None:
        self.statuses += 1


def test_an_observer_that_raises_is_detached_and_the_recording_keeps_every_packet(tmp_path):
    import socket
    import threading
    import time

    from recorder.protocols.vlp16 import BLOCK_FLAG, BLOCK_SIZE, BLOCKS, DATA_SIZE
    from recorder.reading import open_drive
    from recorder.sources.endpoints import parse_endpoint
    from recorder.sources.session import RecordConfig, RecordingSession

    packet = bytearray(DATA_SIZE)
    for b in range(BLOCKS):
        packet[BLOCK_SIZE * b : BLOCK_SIZE * b + 2] = BLOCK_FLAG
    cfg = RecordConfig(tmp_path / "d.mcap", lidar=parse_endpoint("udp://127.0.0.1:0"))
    bad = _Raises()
    session = RecordingSession(cfg, observers=[bad])
    assert session.lidar is not None
    reports = []
    runner = threading.Thread(target=lambda: reports.append(session.run()))
    runner.start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(5):
            sock.sendto(bytes(packet), ("127.0.0.1", session.lidar.port))
        deadline = time.monotonic() + 10
        while session.written("lidar") < 5 and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        sock.close()
        session.stop()
        runner.join(timeout=30)
    assert not runner.is_alive() and session.written("lidar") == 5
    assert bad.statuses == 0  # detached at its first packet, before any second ended
    assert reports[0].notes == ("live view stopped: RuntimeError: viewer gone",)
    assert session.last_status is not None
    with open_drive(cfg.out) as d:
        assert d.message_counts()[lf.TOPIC_RECORDER_STATUS] >= 1


def test_the_line_is_fitted_to_the_terminal_width():
    assert fs.one_line_fit("abc", 25) == "abc" + " " * 22
    cut = fs.one_line_fit("x" * 100, 40)
    assert len(cut) == 40 and cut.endswith("...")
    assert len(fs.one_line_fit("x" * 100, 5)) == 20  # never narrower than 20


def test_the_session_status_line_puts_warnings_and_field_state_before_the_rates():
    from recorder.sources.session import RecordingSession

    stats = lf.RecorderStats(
        1, 17.0, 12_300_000, 170, 0, (lf.StreamStats("lidar", 1, 1, 2, 0, 0, 754.0, True, -0.0021, 0.0),)
    )
    status = lf.RecorderStatus(
        1, lf.FIX_RTK_FIXED, 5, 14, 0, 2, 1.25, 120_000_000_000, 950.0, ("ins silent 3 s",)
    )
    line = RecordingSession.status_line(None, stats, status)  # type: ignore[arg-type]
    assert line == (
        "   17.0 s | !! ins silent 3 s | rtk_fixed 14 sat ins 0x0000 | pps locked | 1.2 m/s | "
        "disk 120 GB 950 min | lidar 754/s bad 2 off -2.1ms | rot 170 12.3 MB"
    )
