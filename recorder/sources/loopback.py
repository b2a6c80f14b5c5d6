"""A bounded loopback sender of real sensor bytes, to exercise the live recorder end to end.

It replays VLP-16 data packets (and position packets) taken from a real capture over UDP at a set
rate, cycling through them, plus Inertial Labs OPVT frames of a straight 4.5 km/h drive at the INS
rate (over UDP or into a file descriptor such as a pty master). After the real-time phase an
optional burst sends data packets at a higher rate. Every send is counted, and the exact byte
sequence is deterministic, so a test can compare the recorder's file against it.

Run as ``python -m recorder.sources.loopback --capture X.pcap --lidar-port P ...``; it prints a
JSON summary of what it sent.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from recorder import logformat as lf
from recorder.imports.pcap import iter_udp
from recorder.protocols.inertiallabs import encode_opvt
from recorder.records import InsSolution

VLP16_DUAL_RATE_HZ = 1508.0


@dataclass(frozen=True)
class SendPlan:
    """What the loopback sender sends: the real-time span and rates, then an optional burst."""

    realtime_s: float = 3.0
    lidar_rate_hz: float = VLP16_DUAL_RATE_HZ
    position_rate_hz: float = 145.0
    ins_rate_hz: float = 50.0
    burst_packets: int = 0
    burst_rate_hz: float = 20 * VLP16_DUAL_RATE_HZ


@dataclass(frozen=True)
class SendReport:
    """What the loopback sender sent, counted per stream."""

    lidar: int
    position: int
    ins_frames: int
    ins_bytes: int
    seconds: float
    burst_seconds: float


def load_capture(path: str | Path) -> tuple[list[bytes], list[bytes]]:
    """(data packets, position packets) of a pcap, valid ones only, in capture order."""
    data, pos = [], []
    for d in iter_udp(Path(path)):
        if d.dport == 2368 and lf.check_vlp16_data_packet(d.payload) is None:
            data.append(d.payload)
        elif d.dport == 8308 and lf.check_vlp16_position_packet(d.payload) is None:
            pos.append(d.payload)
    return data, pos


def ins_frame(i: int, rate_hz: float, t0_ns: int) -> bytes:
    """OPVT frame number ``i`` of a straight drive heading 136 deg at 4.5 km/h."""
    t = t0_ns + round(i * 1e9 / rate_hz)
    s = i / rate_hz * 1.25
    h = math.radians(136.0)
    lat = 39.93 + s * math.cos(h) / 111_000.0
    lon = -77.25 + s * math.sin(h) / (111_000.0 * math.cos(math.radians(39.93)))
    sol = InsSolution(t, 0.5 * math.sin(0.3 * i / rate_hz), 1.0, 136.0, lat, lon, 210.0, (0.87, -0.9, 0.0))
    return encode_opvt(sol)


def send(
    lidar_packets: Sequence[bytes],
    position_packets: Sequence[bytes],
    plan: SendPlan,
    *,
    host: str = "127.0.0.1",
    lidar_port: int,
    position_port: int | None = None,
    ins_port: int | None = None,
    ins_fd: int | None = None,
    ins_t0_ns: int | None = None,
) -> SendReport:
    """Send per ``plan``; return the counts. Packet k of a stream is ``packets[k % len(packets)]``."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
    dst_lidar = (host, lidar_port)
    dst_pos = (host, position_port) if position_port else None
    dst_ins = (host, ins_port) if ins_port else None
    n_l = n_p = n_i = ins_bytes = 0
    t0_ns = time.time_ns() if ins_t0_ns is None else ins_t0_ns
    start = time.perf_counter()
    end_rt = start + plan.realtime_s
    burst_start = end_rt
    nl = len(lidar_packets)
    np_ = len(position_packets)
    sendto = sock.sendto
    total_lidar_rt = int(plan.realtime_s * plan.lidar_rate_hz)
    while True:
        now = time.perf_counter()
        el = now - start
        if now < end_rt:
            due_l = min(total_lidar_rt, int(el * plan.lidar_rate_hz))
        else:
            due_l = total_lidar_rt + min(plan.burst_packets, int((now - burst_start) * plan.burst_rate_hz))
        while n_l < due_l:
            sendto(lidar_packets[n_l % nl], dst_lidar)
            n_l += 1
        if dst_pos is not None and np_:
            while n_p < int(el * plan.position_rate_hz):
                sendto(position_packets[n_p % np_], dst_pos)
                n_p += 1
        if dst_ins is not None or ins_fd is not None:
            while n_i < int(el * plan.ins_rate_hz):
                frame = ins_frame(n_i, plan.ins_rate_hz, t0_ns)
                if dst_ins is not None:
                    sendto(frame, dst_ins)
                else:
                    assert ins_fd is not None
                    os.write(ins_fd, frame)
                n_i += 1
                ins_bytes += len(frame)
        if n_l >= total_lidar_rt + plan.burst_packets and now >= end_rt:
            break
        time.sleep(0.0005)
    stop = time.perf_counter()
    sock.close()
    return SendReport(n_l, n_p, n_i, ins_bytes, stop - start, max(0.0, stop - burst_start))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m recorder.sources.loopback", description=__doc__.split("\n")[0]
    )
    p.add_argument("--capture", required=True, help="pcap with VLP-16 packets to replay")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--lidar-port", type=int, required=True)
    p.add_argument("--position-port", type=int)
    p.add_argument("--ins-port", type=int, help="send OPVT frames to this UDP port")
    p.add_argument("--ins-fd", type=int, help="write OPVT frames to this file descriptor (pty master)")
    p.add_argument("--ins-t0-ns", type=int, help="device time of INS frame 0 (default: now)")
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--rate", type=float, default=VLP16_DUAL_RATE_HZ)
    p.add_argument("--ins-rate", type=float, default=50.0)
    p.add_argument("--burst-packets", type=int, default=0)
    p.add_argument("--burst-rate", type=float, default=20 * VLP16_DUAL_RATE_HZ)
    a = p.parse_args(argv)
    data, pos = load_capture(a.capture)
    if not data:
        print(f"{a.capture}: no VLP-16 data packets", file=sys.stderr)
        return 2
    plan = SendPlan(a.seconds, a.rate, 145.0, a.ins_rate, a.burst_packets, a.burst_rate)
    report = send(
        data,
        pos,
        plan,
        host=a.host,
        lidar_port=a.lidar_port,
        position_port=a.position_port,
        ins_port=a.ins_port,
        ins_fd=a.ins_fd,
        ins_t0_ns=a.ins_t0_ns,
    )
    print(json.dumps(asdict(report)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
