"""Simulated INS and position packets: frames parse back to the truth within quantisation."""

from __future__ import annotations

import numpy as np
import pytest

from canopycorr.frames import matrix_to_attitude, wrap_deg
from recorder.protocols.inertiallabs import FrameParser
from recorder.protocols.nmea import NmeaParser, split_sentence
from recorder.protocols.position import PpsStatus, decode_position_packet
from recorder.sim import ClockConfig, NoiseConfig, SimConfig, SimulatedDrive

NO_NOISE = NoiseConfig(attitude_noise_deg=0.0, heading_noise_deg=0.0, rtk_error_m=0.0, velocity_noise_mps=0.0)


def _parse(sd: SimulatedDrive) -> list:
    parser = FrameParser() if sd.config.ins_protocol == "inertiallabs" else NmeaParser()
    sols = []
    for ev in sd.ins_events():
        sols += [s for _, s in parser.feed(ev.payload, reference_ns=ev.host_time_ns)]
    assert parser.stats.bad_checksum == 0
    return sols


@pytest.mark.parametrize(
    ("protocol", "rate", "att_q", "pos_q"),
    [("inertiallabs", 50.0, 0.005, 0.012), ("nmea", 200.0, 0.005, 0.001)],
)
def test_ins_parses_back_to_the_truth(protocol: str, rate: float, att_q: float, pos_q: float) -> None:
    sd = SimulatedDrive(
        SimConfig(site="site3", duration_s=4.0, ins_protocol=protocol, ins_rate_hz=rate, noise=NO_NOISE)
    )
    sols = _parse(sd)
    assert len(sols) == len(sd.ins_samples) == int(4.0 * rate) + 1
    t_ns = np.array([s.device_time_ns for s in sols])
    assert np.all(np.diff(t_ns) == round(1e9 / rate))
    assert np.all(t_ns % round(1e9 / rate) == 0)  # on whole periods of GPS (and UTC) time
    truth = sd.truth
    rot, pos = truth.body_poses(t_ns * 1e-9)
    roll, pitch, yaw = matrix_to_attitude(rot)
    got = np.array([[s.roll_deg, s.pitch_deg, s.yaw_deg] for s in sols])
    assert np.abs(got[:, 0] - roll).max() <= att_q + 1e-9
    assert np.abs(got[:, 1] - pitch).max() <= att_q + 1e-9
    assert np.abs(wrap_deg(got[:, 2] - yaw)).max() <= att_q + 1e-9
    enu = truth.origin.to_enu(
        [s.latitude_deg for s in sols], [s.longitude_deg for s in sols], [s.altitude_m for s in sols]
    )
    assert np.abs(enu - pos).max() <= pos_q
    if protocol == "inertiallabs":
        vel = np.array([s.velocity_enu_mps for s in sols])
        assert np.linalg.norm(vel, axis=1).mean() == pytest.approx(1.25, abs=0.15)


def test_ins_noise_has_the_configured_size() -> None:
    noise = NoiseConfig(attitude_noise_deg=0.1, heading_noise_deg=0.2, attitude_bias_deg=(0.5, 0.0, 0.0))
    sd = SimulatedDrive(SimConfig(site="site2", duration_s=20.0, noise=noise))
    sols = _parse(sd)
    t = np.array([s.device_time_ns for s in sols]) * 1e-9
    roll, _pitch, yaw = matrix_to_attitude(sd.truth.body_poses(t)[0])
    e_roll = np.array([s.roll_deg for s in sols]) - roll
    e_yaw = wrap_deg(np.array([s.yaw_deg for s in sols]) - yaw)
    assert e_roll.mean() == pytest.approx(0.5, abs=0.03)
    assert e_roll.std() == pytest.approx(0.1, rel=0.15)
    assert e_yaw.std() == pytest.approx(0.2, rel=0.15)


def test_position_packets_and_clocks() -> None:
    sd = SimulatedDrive(SimConfig(site="flat", duration_s=2.0))
    events = list(sd.position_events())
    assert len(events) == pytest.approx(2.0 * 147, abs=2)
    for ev in events[::40]:
        pkt = decode_position_packet(ev.payload)
        assert pkt.pps_status == PpsStatus.LOCKED
        assert split_sentence(pkt.nmea).address == "GPRMC"
        assert pkt.toh_us == (ev.device_time_ns // 1000) % 3_600_000_000
        assert ev.host_time_ns > ev.device_time_ns  # latency
    free = SimulatedDrive(
        SimConfig(
            site="flat", duration_s=1.0, clock=ClockConfig(lidar_pps_locked=False, lidar_offset_s=1430.0)
        )
    )
    ev = next(free.position_events())
    pkt = decode_position_packet(ev.payload)
    assert pkt.pps_status == PpsStatus.ABSENT and pkt.nmea == ""
    assert (ev.device_time_ns - ev.host_time_ns) * 1e-9 == pytest.approx(1430.0, abs=0.01)
    lidar = next(free.lidar_events())
    assert (lidar.device_time_ns - lidar.host_time_ns) * 1e-9 == pytest.approx(1430.0, abs=0.01)


def test_events_are_in_host_order_with_every_stream() -> None:
    sd = SimulatedDrive(SimConfig(site="flat", duration_s=1.0))
    events = list(sd.events())
    host = [e.host_time_ns for e in events]
    assert host == sorted(host)
    kinds = {k: sum(e.kind == k for e in events) for k in ("lidar", "position", "ins")}
    assert kinds == {"lidar": sd.n_lidar_packets, "position": 147, "ins": 51}
    assert sd.n_lidar_packets == pytest.approx(1.0 / 1327.104e-6, abs=1)


def test_rtk_error_is_a_slow_random_walk_of_the_configured_size() -> None:
    noise = NoiseConfig(
        attitude_noise_deg=0.0, heading_noise_deg=0.0, rtk_error_m=0.05, rtk_correlation_s=2.0
    )
    sd = SimulatedDrive(SimConfig(site="flat", duration_s=30.0, ins_protocol="nmea", noise=noise))
    sols = _parse(sd)
    truth = sd.truth
    _, pos = truth.body_poses(np.array([s.device_time_ns for s in sols]) * 1e-9)
    enu = truth.origin.to_enu(
        [s.latitude_deg for s in sols], [s.longitude_deg for s in sols], [s.altitude_m for s in sols]
    )
    err = enu - pos
    rms = np.sqrt((err[:, :2] ** 2).mean())
    assert 0.01 < rms < 0.15  # sigma 0.05 m horizontal, 15 correlation times
    assert np.abs(err[:, :2]).max() < 5 * 0.05 and np.abs(err[:, 2]).max() < 5 * 0.1
    lag1 = np.corrcoef(err[:-1, 0], err[1:, 0])[0, 1]
    assert lag1 > 0.9  # Gauss-Markov over 2 s, sampled every 20 ms: strongly correlated, not white
