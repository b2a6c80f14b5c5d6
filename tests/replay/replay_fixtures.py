"""Fixtures for replay tests: real captures turned into drives, read-back helpers for .rrd files."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest
import rerun.chunk as rc
import velodyne_decoder as vd
from numpy.typing import NDArray

from recorder import logformat as lf
from recorder.writer import DriveWriter

REPO_ROOT = Path(__file__).resolve().parents[2]
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"
VELODYNE = SHARED_DATA / "velodyne"
PCAPS = {
    "example": VELODYNE / "rust-lidar-utils" / "velodyne_example.pcap",
    "vlp16_0x21": VELODYNE / "rust-lidar-utils" / "velodyne_vlp16.pcap",
    "veloview_0x21": VELODYNE / "veloview-vlp16" / "vlp-16-test-90deg-1-50-frames.pcap",
}
NEBULA_BAG = VELODYNE / "nebula-vlp16-dual" / "bag"


def need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real capture {path.name} not available (expected under <repo>/../shared/data)")
    return path


def pcap_packets(pcap: Path) -> Iterator[tuple[float, bytes]]:
    for stamp, data in vd.util.iter_pcap(str(pcap), (None, None)):
        yield float(stamp), bytes(data)


def drive_from_pcap(pcap: Path, out: Path) -> Path:
    """The capture imported as ``canopycorr import --pcap`` does (every packet, capture times kept)."""
    from recorder.imports.pcap import import_pcap

    import_pcap(pcap, out)
    return out


def drive_from_pcap_raw(pcap: Path, out: Path) -> Path:
    """The capture's packets through the recorder's writer with no model metadata at all."""
    with DriveWriter(out, fsync=False) as w:
        for stamp, data in pcap_packets(pcap):
            t_ns = round(stamp * 1e9)
            if len(data) == lf.VLP16_DATA_SIZE:
                w.write_lidar_packet(t_ns, data)
            elif len(data) == lf.VLP16_POSITION_SIZE:
                w.write_position_packet(t_ns, data)
    return out


def bag_scans(bag: Path) -> list[tuple[int, list[int], list[bytes]]]:
    """(log time, packet stamps, packets) of every VelodyneScan in a ROS 2 bag, read with rosbags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    types.update(get_types_from_msg(lf.MSGDEF_VELODYNE_PACKET.split("=" * 80)[0], lf.SCHEMA_VELODYNE_PACKET))
    types.update(
        get_types_from_msg(
            "std_msgs/Header header\nvelodyne_msgs/VelodynePacket[] packets\n", lf.SCHEMA_VELODYNE_SCAN
        )
    )
    store.register(types)
    out = []
    with AnyReader([bag], default_typestore=store) as reader:
        conns = [c for c in reader.connections if c.topic == lf.TOPIC_VELODYNE_PACKETS]
        for conn, t, raw in reader.messages(connections=conns):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            stamps = [p.stamp.sec * 1_000_000_000 + p.stamp.nanosec for p in msg.packets]
            out.append((int(t), stamps, [bytes(p.data) for p in msg.packets]))
    return out


def drive_from_bag(bag: Path, out: Path) -> Path:
    """The bag imported as ``canopycorr import --rosbag`` does."""
    from recorder.imports.rosbag import import_rosbag

    import_rosbag(bag, out)
    return out


def decoder_point_count(packets: list[tuple[float, bytes]], *, relabel_vlp16: bool) -> int:
    """velodyne-decoder's own count for these packets (one stream, no scan cutting of ours)."""
    config = vd.Config()
    if relabel_vlp16:
        config.model = vd.Model.VLP16
        packets = [(s, p[:1205] + b"\x22") for s, p in packets]
    decoder = vd.StreamDecoder(config)
    n = 0
    for stamp, data in packets:
        res = decoder.decode(stamp, data)
        if res is not None:
            n += len(res[1])
    res = decoder.finish()
    return n + (len(res[1]) if res is not None else 0)


def rrd_entity_rows(rrd: Path, entity: str, *, static: bool = False) -> tuple[int, int, set[str]]:
    """(rows, instances of the first data column, timelines) of an entity's temporal (or static)
    data in an .rrd."""
    reader = rc.RrdReader(str(rrd))
    store = reader.store(store=reader.recordings()[0])
    rows = inst = 0
    timelines: set[str] = set()
    for ch in store.stream().filter(content=entity).to_chunks():
        if ch.entity_path != entity or ch.is_static != static:
            continue
        rb = ch.to_record_batch()
        rows += ch.num_rows
        for name in rb.schema.names:
            if name.endswith(":positions") or name.endswith(":scalars"):
                inst += pc.sum(pc.list_value_length(rb.column(name))).as_py() or 0
                break
        timelines.update(n for n in rb.schema.names if ":" not in n and not n.startswith("rerun"))
    return rows, inst, timelines


def rrd_static_column(rrd: Path, entity: str, column: str) -> list[Any]:
    """The values of one component column (e.g. ``SeriesLines:colors``) of an entity's static
    data in an .rrd, flattened over its rows."""
    reader = rc.RrdReader(str(rrd))
    store = reader.store(store=reader.recordings()[0])
    values: list[Any] = []
    for ch in store.stream().filter(content=entity).to_chunks():
        if ch.entity_path != entity or not ch.is_static:
            continue
        rb = ch.to_record_batch()
        if column in rb.schema.names:
            for row in rb.column(column).to_pylist():
                values.extend(row or [])
    return values


@dataclass(frozen=True)
class PointsRow:
    """One row of a Points3D entity read back from an .rrd."""

    clock_ns: int
    positions: NDArray[np.float32]  # (N, 3)
    class_ids: NDArray[np.uint16]  # (N,), empty when the row has none
    colors: NDArray[np.uint32]  # 0xRRGGBBAA, one per point or one for all; empty when none


def _recording(rrd: Path) -> Any:
    reader = rc.RrdReader(str(rrd))
    return reader.store(store=reader.recordings()[0])


def rrd_entity_paths(rrd: Path) -> set[str]:
    """Every entity path holding data (temporal or static) in the recording of an .rrd."""
    return {ch.entity_path for ch in _recording(rrd).stream().to_chunks()}


def rrd_points(rrd: Path, entity: str) -> list[PointsRow]:
    """The temporal rows of a Points3D entity in an .rrd (positions, class ids, colours), in clock order."""
    rows: list[PointsRow] = []
    for ch in _recording(rrd).stream().filter(content=entity).to_chunks():
        if ch.entity_path != entity or ch.is_static:
            continue
        rb = ch.to_record_batch()
        clock = rb.column("clock").cast(pa.int64()).to_numpy()
        positions = rb.column("Points3D:positions")
        ids = rb.column("Points3D:class_ids") if "Points3D:class_ids" in rb.schema.names else None
        colors = rb.column("Points3D:colors") if "Points3D:colors" in rb.schema.names else None
        for i in range(rb.num_rows):
            p = positions[i].values
            xyz = np.empty((0, 3), np.float32) if p is None else p.flatten().to_numpy().reshape(-1, 3)
            c = None if ids is None else ids[i].values
            cls = np.empty(0, np.uint16) if c is None else c.to_numpy(zero_copy_only=False)
            k = None if colors is None else colors[i].values
            rgba = np.empty(0, np.uint32) if k is None else k.to_numpy(zero_copy_only=False)
            rows.append(
                PointsRow(
                    int(clock[i]), xyz.astype(np.float32), cls.astype(np.uint16), rgba.astype(np.uint32)
                )
            )
    return sorted(rows, key=lambda r: r.clock_ns)


# --- simulated drives, shared by every test (and xdist worker) of one session ----------------------
SIM_SECONDS = 10.0
SIM_SEEDS = {"site1": 101, "site2": 202, "site3": 303}


def sim_drive(cache: Path, site: str, *, seconds: float = SIM_SECONDS, seed: int | None = None) -> Path:
    """A short simulated drive, simulated once per session: the first caller writes it under an
    exclusive lock file, the others wait for the finished file."""
    import os
    import time

    from recorder.sim import SimConfig, write_drive

    seed = SIM_SEEDS[site] if seed is None else seed
    out = cache / f"{site}-{seconds:g}s-seed{seed}.mcap"
    lock = out.with_suffix(".lock")
    deadline = time.monotonic() + 240.0
    while not out.exists():
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            if time.monotonic() > deadline:
                raise TimeoutError(f"waited too long for {out} to be simulated") from None
            time.sleep(0.2)
            continue
        os.close(fd)
        part = out.with_suffix(".part")
        write_drive(SimConfig(site=site, duration_s=seconds, seed=seed), part)
        part.rename(out)
    return out
