"""VLP-16 position packets: byte layout, round trip, velodyne-decoder's reading, bad input."""

from __future__ import annotations

import struct

import pytest
import velodyne_decoder as vd
from hypothesis import given
from hypothesis import strategies as st

from recorder.protocols import ProtocolError
from recorder.protocols.nmea import encode_gprmc, split_sentence
from recorder.protocols.position import (
    NMEA_OFFSET,
    POSITION_PACKET_SIZE,
    PositionPacket,
    PpsStatus,
    decode_position_packet,
    encode_position_packet,
)

# 2021-05-20 14:30:07 UTC
UTC_NS = 1621521007 * 1_000_000_000
RMC = encode_gprmc(UTC_NS, 39.939, -77.2568, 1.25, 136.0, time_decimals=0, position_decimals=4, mode="D")


def test_layout_offsets_are_those_of_the_sensor_notes() -> None:
    raw = encode_position_packet(
        PositionPacket(toh_us=1807_123_456, pps_status=PpsStatus.LOCKED, nmea=RMC.decode())
    )
    assert len(raw) == POSITION_PACKET_SIZE
    assert struct.unpack_from("<I", raw, 198)[0] == 1807_123_456
    assert raw[202] == 2
    assert raw[NMEA_OFFSET : NMEA_OFFSET + len(RMC)] == RMC
    assert raw[NMEA_OFFSET + len(RMC) :] == bytes(POSITION_PACKET_SIZE - NMEA_OFFSET - len(RMC))
    assert raw[:187] == bytes(187)


def test_velodyne_decoder_reads_our_packet() -> None:
    raw = encode_position_packet(
        PositionPacket(toh_us=1807_000_000, pps_status=PpsStatus.LOCKED, nmea=RMC.decode(), temp_top_c=41)
    )
    tp = vd.TelemetryPacket(raw)
    assert tp.usec_since_toh == 1807_000_000
    assert str(tp.pps_status).endswith("LOCKED")
    assert tp.temp_board_top == 41
    assert tp.nmea_sentence.strip() == RMC.decode().strip()
    lon, lat, _alt = tp.gps_position
    assert lat == pytest.approx(39.939, abs=2e-6)
    assert lon == pytest.approx(-77.2568, abs=2e-6)
    t = tp.nmea_time
    assert (t.hour, t.minute, t.second) == (14, 30, 7)
    assert split_sentence(tp.nmea_sentence).address == "GPRMC"


@given(
    toh=st.integers(0, 3_599_999_999),
    pps=st.sampled_from(list(PpsStatus)),
    temps=st.tuples(*[st.integers(0, 150)] * 3),
    change=st.integers(-150, 150),
)
def test_round_trip(toh: int, pps: PpsStatus, temps: tuple[int, int, int], change: int) -> None:
    pkt = PositionPacket(toh, pps, RMC.decode().strip(), *temps, temp_change_c=change)
    assert decode_position_packet(encode_position_packet(pkt)) == pkt


def test_bad_input_names_the_problem() -> None:
    with pytest.raises(ProtocolError, match="expected 512 bytes, got 511"):
        decode_position_packet(bytes(511))
    bad = bytearray(encode_position_packet(PositionPacket(0, PpsStatus.ABSENT, "")))
    bad[202] = 7
    with pytest.raises(ProtocolError, match="offset 202"):
        decode_position_packet(bytes(bad))
    with pytest.raises(ProtocolError, match="toh_us"):
        encode_position_packet(PositionPacket(3_600_000_000, PpsStatus.ABSENT, ""))
    with pytest.raises(ProtocolError, match="exceeds 128"):
        encode_position_packet(PositionPacket(0, PpsStatus.ABSENT, "$" + "X" * 130))


@pytest.mark.realdata
def test_real_capture_position_packets_decode(rust_vlp16_pcap, udp_reader) -> None:  # type: ignore[no-untyped-def]
    packets = [p for p in udp_reader(rust_vlp16_pcap) if p.dport == 8308]
    assert len(packets) == 16
    decoded = [decode_position_packet(p.payload) for p in packets]
    assert all(d.pps_status == PpsStatus.ABSENT and d.nmea == "" for d in decoded)
    toh = [d.toh_us for d in decoded]
    assert toh == sorted(toh)
    assert [vd.TelemetryPacket(p.payload).usec_since_toh for p in packets] == toh
