"""NMEA: checksum, encoders, the streaming parser (epoch assembly, bad input counted)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from recorder.protocols import ProtocolError
from recorder.protocols.nmea import (
    KNOT_MPS,
    NmeaParser,
    encode_gpgga,
    encode_gphdt,
    encode_gprmc,
    encode_pashr,
    nmea_checksum,
    sentence,
    split_sentence,
)

UTC_NS = 1621521007_250_000_000  # 2021-05-20 14:30:07.250


def test_checksum_matches_known_sentences() -> None:
    # from the sensor notes: a real VLP-16 GPRMC and a public PASHR example
    assert nmea_checksum("GPRMC,214106,A,3707.8178,N,12139.2690,W,010.3,188.2,230715,013.8,E,D") == 0x05
    assert nmea_checksum("PASHR,145719.272,252.41,T,1.22,0.48,0.01,0.090,0.090,0.116,2,1") == 0x11
    assert (
        sentence("GPHDT,136.00,T")
        == b"$GPHDT,136.00,T*" + f"{nmea_checksum('GPHDT,136.00,T'):02X}".encode() + b"\r\n"
    )


def test_encoders_write_the_fields() -> None:
    s = split_sentence(encode_pashr(UTC_NS, 136.16, -2.32, 12.04))
    assert s.address == "PASHR"
    assert s.fields[:5] == ("143007.250", "136.16", "T", "-2.32", "+12.04")
    g = split_sentence(encode_gpgga(UTC_NS, 39.939, -77.2568, 190.0, geoid_separation_m=-33.0))
    assert g.address == "GPGGA"
    assert g.fields[1:5] == ("3956.3400000", "N", "07715.4080000", "W")
    assert g.fields[8] == "223.000" and g.fields[10] == "-33.000"
    r = split_sentence(encode_gprmc(UTC_NS, 39.939, -77.2568, 1.25, 136.0))
    assert r.fields[1] == "A" and r.fields[8] == "200521"
    assert float(r.fields[6]) == pytest.approx(1.25 / KNOT_MPS, abs=1e-3)
    assert split_sentence(encode_gphdt(359.999)).fields == ("0.00", "T")


def test_split_rejects_bad_sentences() -> None:
    good = encode_gphdt(12.0).decode()
    with pytest.raises(ProtocolError, match="checksum"):
        split_sentence(good.replace("12.00", "13.00"))
    with pytest.raises(ProtocolError, match="start with"):
        split_sentence("GPHDT,1,T*00")
    with pytest.raises(ProtocolError, match="no '\\*hh'"):
        split_sentence("$GPHDT,1,T")


def _epoch(t_ns: int, roll: float, pitch: float, yaw: float, lat: float, lon: float, alt: float) -> bytes:
    return (
        encode_gprmc(t_ns, lat, lon, 1.25, 136.0)
        + encode_pashr(t_ns, yaw, roll, pitch)
        + encode_gpgga(t_ns, lat, lon, alt, geoid_separation_m=-33.0)
    )


@given(
    roll=st.floats(-60, 60),
    pitch=st.floats(-60, 60),
    yaw=st.floats(0, 359.99),
    lat=st.floats(-89, 89),
    lon=st.floats(-179.9, 179.9),
    alt=st.floats(-100, 5000),
    ms=st.integers(0, 86_399_999),
)
def test_parser_returns_the_values_within_their_resolution(
    roll: float, pitch: float, yaw: float, lat: float, lon: float, alt: float, ms: int
) -> None:
    t_ns = 1621468800_000_000_000 + ms * 1_000_000
    parser = NmeaParser()
    out = list(parser.feed(_epoch(t_ns, roll, pitch, yaw, lat, lon, alt)))
    assert len(out) == 1
    _, sol = out[0]
    assert sol.device_time_ns == t_ns
    assert sol.roll_deg == pytest.approx(roll, abs=0.005 + 1e-9)
    assert sol.pitch_deg == pytest.approx(pitch, abs=0.005 + 1e-9)
    assert math.isclose(sol.yaw_deg, round(yaw, 2) % 360.0, abs_tol=1e-9)
    assert sol.latitude_deg == pytest.approx(lat, abs=1e-8)
    assert sol.longitude_deg == pytest.approx(lon, abs=1e-8)
    assert sol.altitude_m == pytest.approx(alt, abs=0.0006)
    ve, vn, vu = sol.velocity_enu_mps
    assert math.hypot(ve, vn) == pytest.approx(1.25, abs=1e-3) and math.isnan(vu)
    assert sol.status == 4
    assert parser.stats.solutions == 1 and parser.stats.bad_checksum == 0


def test_parser_survives_chunking_garbage_and_bad_checksums() -> None:
    t0 = 1621521000_000_000_000
    stream = bytearray()
    for k in range(20):
        stream += _epoch(t0 + k * 20_000_000, 1.0, 2.0, 136.0, 39.939, -77.2568, 190.0)
    corrupt = bytearray(_epoch(t0 + 20 * 20_000_000, 1.0, 2.0, 136.0, 39.939, -77.2568, 190.0))
    corrupt[corrupt.index(b"$PASHR") + 10] ^= 0x01  # breaks the PASHR checksum: epoch lost
    stream = b"\x00\xffgarbage" + stream[:500] + b"$$noise\r\n" + stream[500:] + corrupt + sentence("PXYZ,1")
    parser = NmeaParser()
    sols = []
    for i in range(0, len(stream), 7):  # 7-byte chunks: every split position occurs
        sols += [s for _, s in parser.feed(stream[i : i + 7], reference_ns=t0)]
    assert len(sols) == 20
    assert [s.device_time_ns for s in sols] == [t0 + k * 20_000_000 for k in range(20)]
    assert parser.stats.bad_checksum == 1
    assert parser.stats.malformed == 1  # "$$noise" has no checksum
    assert parser.stats.unsupported == 1  # $PXYZ
    assert parser.stats.garbage_bytes >= 9


def test_parser_without_rmc_uses_the_reference_date() -> None:
    t_ns = 1621521007_250_000_000
    data = encode_pashr(t_ns, 10.0, 1.0, 2.0) + encode_gpgga(t_ns, 39.9, -77.2, 190.0)
    ((_, sol),) = NmeaParser().feed(data, reference_ns=t_ns + 3_600_000_000_000)
    assert sol.device_time_ns == t_ns
    assert all(math.isnan(v) for v in sol.velocity_enu_mps)
