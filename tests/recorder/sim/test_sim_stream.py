"""Streaming a drive as live sensors: UDP on loopback and a pseudo-terminal, the same bytes."""

from __future__ import annotations

import socket
import threading

import pytest
import serial

from recorder.protocols.inertiallabs import FrameParser
from recorder.sim import SimConfig, SimulatedDrive
from recorder.sim.stream import PtyTarget, StreamTargetError, UdpTarget, parse_udp, stream_events


def _receiver(sock: socket.socket, out: list[bytes], stop: threading.Event) -> None:
    sock.settimeout(0.2)
    while not stop.is_set():
        try:
            out.append(sock.recv(2048))
        except TimeoutError:
            continue


def test_udp_loopback_delivers_every_packet() -> None:
    sd = SimulatedDrive(SimConfig(site="flat", duration_s=0.6, seed=1))
    expected = {k: [e.payload for e in sd.events() if e.kind == k] for k in ("lidar", "position", "ins")}
    socks, got, threads = {}, {}, []
    stop = threading.Event()
    for kind in expected:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        s.bind(("127.0.0.1", 0))
        socks[kind], got[kind] = s, []
        threads.append(threading.Thread(target=_receiver, args=(s, got[kind], stop), daemon=True))
    for t in threads:
        t.start()
    targets = {k: UdpTarget(f"udp://127.0.0.1:{s.getsockname()[1]}") for k, s in socks.items()}
    report = stream_events(sd.events(), targets, rate=2.0)  # bounded: 0.3 s of pacing
    for _ in range(50):
        if all(len(got[k]) == len(v) for k, v in expected.items()):
            break
        threading.Event().wait(0.05)
    stop.set()
    for t in threads:
        t.join(timeout=2)
    for target in targets.values():
        target.close()
    for s in socks.values():
        s.close()
    assert report.sent == {k: len(v) for k, v in expected.items()}
    assert got == expected
    assert report.wall_s >= 0.6 / 2.0 - 0.05  # paced, not a burst


def test_pty_carries_the_ins_frames() -> None:
    sd = SimulatedDrive(SimConfig(site="flat", duration_s=0.5, seed=2))
    target = PtyTarget()
    port = serial.Serial(target.name, 460800, timeout=0.5)
    try:
        report = stream_events(sd.ins_events(), {"ins": target}, rate=0.0)
        data = b""
        while len(data) < 26 * 100:
            chunk = port.read(4096)
            if not chunk:
                break
            data += chunk
    finally:
        port.close()
        target.close()
    assert report.sent == {"ins": 26} and target.dropped_bytes == 0
    parser = FrameParser()
    frames = [f for f, _ in parser.feed(data, reference_ns=sd.clocks.start_ns)]
    assert frames == [s.payload for s in sd.ins_samples]
    assert parser.stats.bad_checksum == 0


def test_bad_targets() -> None:
    assert parse_udp("udp://127.0.0.1:2368") == ("127.0.0.1", 2368)
    for bad in ("udp://127.0.0.1", "tcp://127.0.0.1:1", "/dev/ttyUSB0"):
        with pytest.raises(StreamTargetError, match="udp://HOST:PORT or pty"):
            parse_udp(bad)
