"""Shared fixtures for the recorder tests: the real captures and an independent pcap reader."""

from __future__ import annotations

import socket
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import dpkt
import pytest
from rosbags.highlevel import AnyReader

REPO_ROOT = Path(__file__).resolve().parents[2]
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"
VELODYNE = SHARED_DATA / "velodyne"

VELOVIEW_PCAP = VELODYNE / "veloview-vlp16" / "vlp-16-test-90deg-1-50-frames.pcap"
RUST_EXAMPLE_PCAP = VELODYNE / "rust-lidar-utils" / "velodyne_example.pcap"
RUST_VLP16_PCAP = VELODYNE / "rust-lidar-utils" / "velodyne_vlp16.pcap"
NEBULA_BAG = VELODYNE / "nebula-vlp16-dual" / "bag"


@dataclass(frozen=True)
class UdpPacket:
    """One UDP datagram of a capture, read independently of the recorder (dpkt only)."""

    time_ns: int
    dport: int
    payload: bytes


def read_udp(path: Path) -> list[UdpPacket]:
    """Every UDP datagram of a pcap with its capture time, in file order."""
    out = []
    with open(path, "rb") as f:
        for ts, buf in dpkt.pcap.Reader(f):
            ip = dpkt.ethernet.Ethernet(buf).data
            udp = ip.data
            out.append(UdpPacket(round(ts * 1e9), int(udp.dport), bytes(udp.data)))
    return out


def _require(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real capture not available: {path.name} (expected under ../shared/data)")
    return path


@pytest.fixture
def veloview_pcap() -> Path:
    return _require(VELOVIEW_PCAP)


@pytest.fixture
def rust_example_pcap() -> Path:
    return _require(RUST_EXAMPLE_PCAP)


@pytest.fixture
def rust_vlp16_pcap() -> Path:
    return _require(RUST_VLP16_PCAP)


@pytest.fixture
def nebula_bag() -> Path:
    return _require(NEBULA_BAG)


@pytest.fixture
def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (for a recorder started as a subprocess)."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = int(probe.getsockname()[1])
    probe.close()
    return port


@pytest.fixture
def udp_reader() -> Callable[[Path], list[UdpPacket]]:
    return read_udp


def rosbags_deserialise_all(path: Path) -> dict[str, int]:
    """Open a drive with rosbags' AnyReader, deserialise every message; messages per topic."""
    counts: dict[str, int] = {}
    with AnyReader([path]) as r:
        for conn, _t, raw in r.messages():
            r.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


@pytest.fixture
def rosbags_check() -> Callable[[Path], dict[str, int]]:
    return rosbags_deserialise_all


_CAPTURE_FIXTURES = {"veloview_pcap", "rust_example_pcap", "rust_vlp16_pcap", "nebula_bag"}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test that reads a real capture ``realdata`` (select or skip with ``-m``)."""
    for item in items:
        params = getattr(getattr(item, "callspec", None), "params", {})
        used = set(getattr(item, "fixturenames", ())) | {v for v in params.values() if isinstance(v, str)}
        if _CAPTURE_FIXTURES & used:
            item.add_marker(pytest.mark.realdata)
