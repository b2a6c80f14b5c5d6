"""Inertial Labs binary protocol: framing, OPVT layout and scalings, the streaming parser."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from recorder.clock import LEAP_SECONDS, resolve_ms_of_week
from recorder.clock import gps_time_to_utc_ns as gps_to_utc_ns
from recorder.clock import utc_ns_to_gps_time as utc_ns_to_gps
from recorder.protocols import ProtocolError
from recorder.protocols.inertiallabs import (
    OPVT_FRAME_SIZE,
    FrameParser,
    ImuExtras,
    build_command,
    build_frame,
    checksum,
    decode_opvt,
    decode_opvt_payload,
    encode_opvt,
)
from recorder.records import InsSolution

T_NS = 1621521007_240_000_000  # 2021-05-20 14:30:07.240 UTC


def _solution(**kw: float) -> InsSolution:
    base: dict = dict(
        device_time_ns=T_NS,
        roll_deg=2.32,
        pitch_deg=-12.04,
        yaw_deg=136.16,
        latitude_deg=39.9390123,
        longitude_deg=-77.2568456,
        altitude_m=190.57,
        velocity_enu_mps=(0.87, -0.9, 0.05),
    )
    base.update(kw)
    return InsSolution(**base)


def test_sdk_example_frame() -> None:
    # GetDevInfo from the sensor notes: AA 55 00 00 07 00 12 19 00
    assert build_command(0x12) == bytes.fromhex("aa55000007001219 00".replace(" ", ""))


def test_opvt_frame_layout() -> None:
    frame = encode_opvt(_solution(), ImuExtras(gyro_dps=(1.5, -2.0, 0.3), accel_g=(0.01, -0.2, 0.98)))
    assert len(frame) == OPVT_FRAME_SIZE == 100
    assert frame[:4] == b"\xaa\x55\x01\x52"
    assert struct.unpack_from("<H", frame, 4)[0] == 98  # total length - 2
    assert struct.unpack_from("<H", frame, 98)[0] == sum(frame[2:98]) & 0xFFFF
    p = frame[6:98]
    assert struct.unpack_from("<Hhh", p, 0) == (13616, -1204, 232)  # 0x07 heading/pitch/roll x100
    assert struct.unpack_from("<hhh", p, 6) == (15, -20, 3)  # 0x20 gyro x KG=10
    assert struct.unpack_from("<hhh", p, 12) == (40, -800, 3920)  # 0x22 accel x KA=4000
    assert struct.unpack_from("<iii", p, 30) == (399390123, -772568456, 19057)  # 0x10
    assert struct.unpack_from("<iii", p, 42) == (87, -90, 5)  # 0x12 velocity ENU x100
    week, ms = utc_ns_to_gps(T_NS)
    assert struct.unpack_from("<I", p, 76)[0] == ms  # 0x01 GPS ms of week
    assert ms % 1000 == 240 and (gps_to_utc_ns(week, ms) == T_NS)


def test_gps_time_uses_the_leap_seconds() -> None:
    week, ms = utc_ns_to_gps(T_NS)
    assert LEAP_SECONDS == 18
    assert gps_to_utc_ns(week, ms) == T_NS
    assert gps_to_utc_ns(week, ms, leap_seconds=0) == T_NS + 18_000_000_000
    # the week is resolved against a reference up to half a week away, across a week boundary
    assert resolve_ms_of_week(ms, T_NS + 3 * 86_400 * 10**9) == T_NS
    assert resolve_ms_of_week(5, gps_to_utc_ns(week + 1, 0) - 1_000_000) == gps_to_utc_ns(week + 1, 5)


@settings(max_examples=200)
@given(
    roll=st.floats(-180, 180),
    pitch=st.floats(-90, 90),
    yaw=st.floats(0, 360, exclude_max=True),
    lat=st.floats(-90, 90),
    lon=st.floats(-180, 180),
    alt=st.floats(-500, 9000),
    vel=st.tuples(*[st.floats(-50, 50)] * 3),
    ms=st.integers(0, 604_799_999),
)
def test_round_trip_within_quantisation(roll, pitch, yaw, lat, lon, alt, vel, ms) -> None:  # type: ignore[no-untyped-def]
    week = 2158
    t_ns = gps_to_utc_ns(week, ms)
    sol = _solution(
        device_time_ns=t_ns, roll_deg=roll, pitch_deg=pitch, yaw_deg=yaw, latitude_deg=lat,
        longitude_deg=lon, altitude_m=alt, velocity_enu_mps=vel,
    )  # fmt: skip
    back = decode_opvt(encode_opvt(sol), reference_ns=t_ns + 86_400 * 10**9)
    assert back.device_time_ns == t_ns and back.gps_ms_of_week == ms
    assert back.roll_deg == pytest.approx(roll, abs=0.005 + 1e-9)
    assert back.pitch_deg == pytest.approx(pitch, abs=0.005 + 1e-9)
    assert (back.yaw_deg - yaw + 180) % 360 - 180 == pytest.approx(0.0, abs=0.005 + 1e-9)
    assert back.latitude_deg == pytest.approx(lat, abs=0.5e-7 + 1e-12)
    assert back.longitude_deg == pytest.approx(lon, abs=0.5e-7 + 1e-12)
    assert back.altitude_m == pytest.approx(alt, abs=0.005 + 1e-9)
    for a, b in zip(back.velocity_enu_mps, vel, strict=True):
        assert a == pytest.approx(b, abs=0.005 + 1e-9)


def test_payload_fields_decode() -> None:
    ex = ImuExtras(gyro_dps=(1.5, -2.0, 0.3), satellites=17, pressure_pa=98600.0, temperature_c=31.4)
    data = decode_opvt_payload(encode_opvt(_solution(), ex)[6:-2])
    assert (data.gyro_x_dps, data.gyro_y_dps, data.gyro_z_dps) == (1.5, -2.0, 0.3)
    assert data.satellites == 17 and data.pressure_pa == 98600.0 and data.temperature_c == 31.4
    assert data.gnss_speed_mps == pytest.approx(1.25, abs=0.01)
    assert data.gnss_track_deg == pytest.approx(135.97, abs=0.01)


def test_decode_names_the_bad_field() -> None:
    frame = bytearray(encode_opvt(_solution()))
    with pytest.raises(ProtocolError, match="expected 100"):
        decode_opvt(bytes(frame[:-1]))
    bad = bytearray(frame)
    bad[50] ^= 0xFF
    with pytest.raises(ProtocolError, match="offset 98 checksum"):
        decode_opvt(bytes(bad))
    bad = bytearray(frame)
    bad[3] = 0x53
    with pytest.raises(ProtocolError, match="type/id"):
        decode_opvt(bytes(bad))
    with pytest.raises(ProtocolError, match="roll_deg"):
        encode_opvt(_solution(roll_deg=400.0))


def test_stream_parser_resyncs_and_counts() -> None:
    frames = [encode_opvt(_solution(device_time_ns=T_NS + k * 20_000_000)) for k in range(30)]
    broken = bytearray(frames[10])
    broken[40] ^= 0x10  # bad checksum
    other = build_frame(0x01, 0x33, bytes(40))  # a valid frame of another format
    truncated_header = b"\xaa\x55\x01\x52\xff\xff"  # absurd length
    stream = (
        b"\x13\x37\xaa"
        + b"".join(frames[:10])
        + bytes(broken)
        + truncated_header
        + other
        + b"junk\xaa"
        + b"".join(frames[11:])
    )
    parser = FrameParser()
    got = []
    for i in range(0, len(stream), 13):
        got += list(parser.feed(stream[i : i + 13], reference_ns=T_NS))
    assert [f for f, _ in got] == frames[:10] + frames[11:]
    assert [s.device_time_ns for _, s in got] == [T_NS + k * 20_000_000 for k in range(30) if k != 10]
    st_ = parser.stats
    assert (st_.frames, st_.bad_checksum, st_.bad_length, st_.unsupported) == (29, 1, 1, {0x33: 1})
    assert st_.garbage_bytes > 0 and parser.pending == 0


def test_checksum_is_a_16_bit_sum() -> None:
    assert checksum(b"\xff" * 300) == (255 * 300) & 0xFFFF
