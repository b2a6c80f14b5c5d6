"""A simulated drive: the byte streams of a VLP-16 and an INS-GNSS, in host receive order.

:class:`SimulatedDrive` builds the terrain, vehicle, orchard and clocks from a :class:`SimConfig`
and yields :class:`SensorEvent` records (LiDAR data packets, position packets, INS frames) merged
by host receive time, exactly what the sensors would put on the wire; :attr:`SimulatedDrive.truth`
answers what really happened.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from recorder.protocols import nmea
from recorder.protocols.position import PositionPacket, PpsStatus, encode_position_packet
from recorder.sim.clocks import Clocks
from recorder.sim.config import SimConfig
from recorder.sim.ins import InsSample, simulate_ins
from recorder.sim.lidar import DATA_PACKET_SIZE, Vlp16
from recorder.sim.truth import GroundTruth
from recorder.sim.vehicle import Drive
from recorder.sim.world import Orchard

KIND_LIDAR = "lidar"
KIND_POSITION = "position"
KIND_INS = "ins"
LIDAR_BATCH_PACKETS = 300


@dataclass(frozen=True)
class SensorEvent:
    """One datagram / serial chunk as the host receives it."""

    kind: str
    host_time_ns: int
    device_time_ns: int
    payload: bytes


class SimulatedDrive:
    """One drive; building it is cheap (the leaf voxels are made on first use)."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.clocks = Clocks(config)
        self.drive = Drive(config)
        self.orchard = Orchard(config, self.drive.terrain, self.drive.s_lo, self.drive.s_hi)

    @cached_property
    def truth(self) -> GroundTruth:
        return GroundTruth(self.config, self.drive, self.orchard, self.clocks)

    @cached_property
    def lidar(self) -> Vlp16:
        return Vlp16(self.config, self.drive, self.orchard, self.clocks)

    @cached_property
    def ins_samples(self) -> list[InsSample]:
        return simulate_ins(self.config, self.drive, self.clocks, self.truth.origin)

    @property
    def n_lidar_packets(self) -> int:
        return self.lidar.n_packets

    def lidar_events(self) -> Iterator[SensorEvent]:
        """VLP-16 data packets in firing order."""
        lidar, cfg = self.lidar, self.config
        for p0 in range(0, lidar.n_packets, LIDAR_BATCH_PACKETS):
            p1 = min(p0 + LIDAR_BATCH_PACKETS, lidar.n_packets)
            tp, pk = lidar.packets(p0, p1)
            raw = pk.tobytes()
            rng = np.random.default_rng([cfg.seed, 61, p0])
            t_done = tp + lidar.period_s  # a packet leaves once its last firing is done
            host = self.clocks.host_ns(t_done, cfg.clock.lidar_latency_s, cfg.clock.lidar_jitter_s, rng)
            dev = self.clocks.lidar_device_ns(tp)
            for k in range(p1 - p0):
                yield SensorEvent(
                    KIND_LIDAR,
                    int(host[k]),
                    int(dev[k]),
                    raw[k * DATA_PACKET_SIZE : (k + 1) * DATA_PACKET_SIZE],
                )

    def position_events(self) -> Iterator[SensorEvent]:
        """512-byte position packets; with PPS lock each carries the last second's ``$GPRMC``."""
        cfg = self.config
        period = 1.0 / cfg.position_rate_hz
        t = np.arange(0.37 * period, cfg.duration_s, period)
        rng = np.random.default_rng([cfg.seed, 62])
        host = self.clocks.host_ns(t, cfg.clock.lidar_latency_s, cfg.clock.lidar_jitter_s, rng)
        dev = self.clocks.lidar_device_ns(t)
        toh = self.clocks.toh_us(t)
        locked = cfg.clock.lidar_pps_locked
        utc_s = self.clocks.utc_ns(t) // 1_000_000_000
        _, pos = self.drive.poses_world(t)
        lat, lon, _ = self.truth.origin.to_lla(pos)
        speed = cfg.speed_kmh / 3.6
        cache: dict[int, str] = {}
        for k in range(len(t)):
            sentence = ""
            if locked:
                sec = int(utc_s[k])
                if sec not in cache:
                    cache.clear()
                    raw = nmea.encode_gprmc(
                        sec * 1_000_000_000,
                        float(lat[k]),
                        float(lon[k]),
                        speed,
                        self.truth.row_bearing_deg,
                        time_decimals=0,
                        position_decimals=4,
                        mode="D",
                    )
                    cache[sec] = raw.decode("ascii")
                sentence = cache[sec]
            packet = PositionPacket(
                toh_us=int(toh[k]),
                pps_status=PpsStatus.LOCKED if locked else PpsStatus.ABSENT,
                nmea=sentence,
                temp_top_c=41,
                temp_bottom_c=38,
                temp_adc_calibration_c=37,
                temp_change_c=1,
                seconds_since_adc_calibration=int(600 + t[k]),
                adc_calibration_reason=1,
                temp_at_powerup_c=30,
            )
            yield SensorEvent(KIND_POSITION, int(host[k]), int(dev[k]), encode_position_packet(packet))

    def ins_events(self) -> Iterator[SensorEvent]:
        """INS output, one event per sample (an OPVT frame or the epoch's NMEA sentences)."""
        cfg = self.config
        samples = self.ins_samples
        t = np.array([s.t_rel for s in samples])
        rng = np.random.default_rng([cfg.seed, 63])
        host = self.clocks.host_ns(t, cfg.clock.ins_latency_s, cfg.clock.ins_jitter_s, rng)
        for k, sample in enumerate(samples):
            yield SensorEvent(KIND_INS, int(host[k]), sample.solution.device_time_ns, sample.payload)

    def events(self) -> Iterator[SensorEvent]:
        """Every event of the drive, ordered by host receive time."""
        return heapq.merge(
            self.lidar_events(), self.position_events(), self.ins_events(), key=lambda e: e.host_time_ns
        )
