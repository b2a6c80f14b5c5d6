"""Import a VLP-16 pcap/pcapng capture into a drive: every data and position packet, capture time kept.

The capture time of each datagram becomes its receive stamp (``log_time``); device time comes from
the packet's own top-of-hour stamp, resolved against the capture time. The sensor model goes into
the ``canopycorr.lidar`` metadata record: the ``--model`` override when given, otherwise the
product id (byte 1205), except that early-firmware VLP-16 units write 0x21 (the HDL-32E's id):
then the packet interval decides (VLP-16: 1327 us single, 664 us dual; HDL-32E: 553 us).
"""

from __future__ import annotations

import itertools
import statistics
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import dpkt
import numpy as np
from tqdm import tqdm

from recorder import logformat as lf
from recorder import metadata as md
from recorder.devicetime import NO_INS_NOTE, AnchorCollector, coverage_note
from recorder.errors import RecorderError
from recorder.imports.ins_csv import InsCsvRow, read_ins_csv
from recorder.writer import DriveWriter

PRODUCT_IDS = {
    0x21: "HDL32E",
    0x22: "VLP16",
    0x24: "PuckHiRes",
    0x28: "VLP32C",
    0xA1: "VLS128",
}
MODELS = ("VLP16", "PuckHiRes", "HDL32E", "VLP32C", "VLS128")
RETURN_MODES = {0x37: "strongest", 0x38: "last", 0x39: "dual"}
LIDAR_PORT = 2368
POSITION_PORT = 8308
INS_PROTOCOL_CSV = "csv"


class CaptureError(RecorderError):
    """A capture that cannot be read (names the file, the packet index and what is wrong)."""


@dataclass
class PcapImportReport:
    """What an import read and wrote."""

    source: Path
    output: Path
    lidar_packets: int = 0
    position_packets: int = 0
    malformed: int = 0
    other_packets: int = 0
    ins_solutions: int = 0
    rotations: int = 0
    model: str = ""
    model_source: str = ""
    product_id: int | None = None
    return_mode: str = ""
    notes: list[str] = field(default_factory=list)
    time_notes: list[str] = field(default_factory=list)
    """No INS, or an INS whose time range does not cover the LiDAR's (ISO UTC ranges)."""
    write_error: str | None = None  # the writer's first error (it stopped writing there)


@dataclass(frozen=True)
class UdpDatagram:
    """One UDP datagram of a capture: capture time (ns), destination port, payload."""

    time_ns: int
    dport: int
    payload: bytes


@dataclass
class FrameTally:
    """Frames an :func:`iter_udp` pass read, and how many of them were not UDP over IPv4."""

    frames: int = 0
    not_udp: int = 0


def iter_udp(path: Path, tally: FrameTally | None = None) -> Iterator[UdpDatagram]:
    """UDP datagrams of a pcap or pcapng file with capture times (Ethernet, Linux SLL or raw IP).

    Frames that are not UDP over IPv4 are skipped; ``tally`` (when given) counts them.
    """
    tally = tally if tally is not None else FrameTally()
    with open(path, "rb") as f:
        magic = f.read(4)
        f.seek(0)
        try:
            reader = dpkt.pcapng.Reader(f) if magic == b"\x0a\x0d\x0d\x0a" else dpkt.pcap.Reader(f)
        except (ValueError, dpkt.dpkt.UnpackError) as e:
            raise CaptureError(f"{path}: not a pcap/pcapng capture ({e})") from None
        link = reader.datalink()
        index = -1
        try:
            for index, (ts, buf) in enumerate(reader):  # noqa: B007 - index used after the loop
                tally.frames += 1
                if link == dpkt.pcap.DLT_EN10MB:
                    ip = dpkt.ethernet.Ethernet(buf).data
                elif link == dpkt.pcap.DLT_LINUX_SLL:
                    ip = dpkt.sll.SLL(buf).data
                elif link in (dpkt.pcap.DLT_RAW, 101):
                    ip = dpkt.ip.IP(buf)
                else:
                    raise CaptureError(f"{path}: link type {link} not supported (Ethernet, SLL, raw IP)")
                if not isinstance(ip, dpkt.ip.IP) or not isinstance(ip.data, dpkt.udp.UDP):
                    tally.not_udp += 1
                    continue
                yield UdpDatagram(round(float(ts) * 1e9), int(ip.data.dport), bytes(ip.data.data))
        except (dpkt.dpkt.NeedData, dpkt.dpkt.UnpackError) as e:
            raise CaptureError(f"{path}: packet {index + 1} cut off or corrupt ({e})") from None


def detect_model(data_packets: list[tuple[int, bytes]]) -> tuple[str, str, int | None]:
    """(model, how it was decided, product id) from the first data packets (capture ns, payload)."""
    if not data_packets:
        return "VLP16", "default (no data packets)", None
    pid = data_packets[0][1][1205]
    if pid != 0x21:
        return PRODUCT_IDS.get(pid, f"unknown_0x{pid:02x}"), "product id", pid
    toh = [lf.vlp16_top_of_hour_us(p) for _, p in data_packets]
    deltas = [b - a for a, b in itertools.pairwise(toh) if 0 < b - a < 10_000]
    if deltas and statistics.median(deltas) > 600:
        return "VLP16", "packet interval (early VLP-16 firmware writes product id 0x21)", pid
    return "HDL32E", "product id", pid


def import_pcap(
    pcap: str | Path,
    out: str | Path,
    *,
    model: str | None = None,
    ins_csv: str | Path | None = None,
    lidar_port: int = LIDAR_PORT,
    position_port: int = POSITION_PORT,
    compression: str = "zstd",
    progress: bool = False,
    site: str = "",
) -> PcapImportReport:
    """Write every data and position packet of ``pcap`` (and the INS CSV rows) to the drive ``out``.

    The metadata records (:mod:`recorder.metadata`) name the site, the import's configuration, the
    sensor model and how it was decided, and the default (study) mount and nozzle distances.
    """
    pcap, out = Path(pcap), Path(out)
    if model is not None and model not in MODELS:
        raise ValueError(f"--model {model!r}: choose one of {', '.join(MODELS)}")
    if not pcap.exists():
        raise CaptureError(f"{pcap}: no such file")
    report = PcapImportReport(pcap, out)
    # first pass over the head of the capture: model and return mode (the whole file if it holds
    # no data packet, so a capture without any VLP-16 packet is refused before a drive is written)
    head: list[tuple[int, bytes]] = []
    tally = FrameTally()
    ports: dict[int, int] = {}
    for d in iter_udp(pcap, tally):
        ports[d.dport] = ports.get(d.dport, 0) + 1
        if d.dport == lidar_port and len(d.payload) == lf.VLP16_DATA_SIZE:
            head.append((d.time_ns, d.payload))
            if len(head) >= 64:
                break
    if not head and position_port not in ports:
        seen = ", ".join(f"{port} ({n})" for port, n in sorted(ports.items())) or "none"
        raise CaptureError(
            f"{pcap}: no VLP-16 packets: {tally.frames} frames, {tally.not_udp} not UDP over IPv4, "
            f"UDP ports seen: {seen}; expected 1206-byte data packets on port {lidar_port} "
            f"or position packets on port {position_port}"
        )
    detected, how, pid = detect_model(head)
    report.product_id = pid
    report.model, report.model_source = (model, "override") if model else (detected, how)
    if model and pid is not None and PRODUCT_IDS.get(pid) != model:
        report.notes.append(f"product id 0x{pid:02x} in the packets; model {model} forced")
    report.return_mode = RETURN_MODES.get(head[0][1][1204], "unknown") if head else "unknown"
    ins_rows: list[InsCsvRow] = read_ins_csv(ins_csv) if ins_csv is not None else []
    config = {
        "pcap": pcap.name,
        "ins_csv": Path(ins_csv).name if ins_csv else None,
        "model": model,
        "lidar_port": lidar_port,
        "position_port": position_port,
        "compression": compression,
    }
    lidar_rec = md.lidar_record(
        report.model, return_mode=report.return_mode, model_source=report.model_source, product_id=pid
    )
    metadata = md.drive_records(
        md.recording_record(md.SOURCE_PCAP, config, site=site),
        lidar_rec,
        ins=md.ins_record(INS_PROTOCOL_CSV) if ins_rows else None,
    )
    bar = tqdm(total=pcap.stat().st_size, unit="B", unit_scale=True, desc=pcap.name, disable=not progress)
    ins_i = 0
    lidar_stamps: list[tuple[int, int]] = []  # (receive ns, top-of-hour us): the first and the last packet
    anchors = AnchorCollector()
    other_ports: dict[int, int] = {}
    tally = FrameTally()
    with DriveWriter(out, metadata=metadata, compression=compression) as w:
        for d in iter_udp(pcap, tally):
            bar.update(len(d.payload) + 58)
            while ins_i < len(ins_rows) and ins_rows[ins_i].receive_ns <= d.time_ns:
                w.write_ins_solution(ins_rows[ins_i].receive_ns, ins_rows[ins_i].solution)
                ins_i += 1
            if d.dport in (lidar_port, position_port):
                lidar = d.dport == lidar_port
                protocol = lf.PROTOCOL_VLP16_DATA if lidar else lf.PROTOCOL_VLP16_POSITION
                outcome = w.write_vlp16(protocol, d.time_ns, d.payload)
                if outcome == "malformed":
                    report.malformed += 1
                elif lidar:
                    report.lidar_packets += 1
                    lidar_stamps[min(len(lidar_stamps), 1) :] = [
                        (d.time_ns, lf.vlp16_top_of_hour_us(d.payload))
                    ]
                else:
                    report.position_packets += 1
                    anchors.add(d.time_ns, d.payload)
            else:
                report.other_packets += 1
                other_ports[d.dport] = other_ports.get(d.dport, 0) + 1
        for row in ins_rows[ins_i:]:
            w.write_ins_solution(row.receive_ns, row.solution)
        report.ins_solutions = len(ins_rows)
    bar.close()
    report.rotations = w.rotations_written
    report.time_notes = _time_notes(lidar_stamps, anchors, ins_rows)
    if other_ports:
        seen = ", ".join(f"{port} ({n})" for port, n in sorted(other_ports.items()))
        report.notes.append(
            f"{report.other_packets} UDP datagrams on other ports ignored: {seen}; "
            f"data port {lidar_port}, position port {position_port}"
        )
    if tally.not_udp:
        report.notes.append(
            f"{tally.not_udp} of {tally.frames} frames are not UDP over IPv4 and were ignored"
        )
    if w.write_errors:
        report.notes.append(f"write errors: {w.write_errors} ({w.last_error})")
        report.write_error = w.last_error or "write error"
    return report


def _time_notes(
    lidar_stamps: list[tuple[int, int]], anchors: AnchorCollector, ins_rows: list[InsCsvRow]
) -> list[str]:
    """No INS, or an INS whose device time does not cover the LiDAR's: one line each."""
    if not ins_rows:
        return [NO_INS_NOTE]
    if not lidar_stamps:
        return []
    rx = np.array([t for t, _ in lidar_stamps], dtype=np.int64)
    toh = np.array([u for _, u in lidar_stamps], dtype=np.int64)
    base = anchors.base()  # GPS time when locked; a free-running clock says nothing: the capture clock
    lidar = base.resolve(toh, rx) if base.locked else rx
    ins = [r.solution.device_time_ns for r in ins_rows]
    note = coverage_note((int(lidar.min()), int(lidar.max())), (min(ins), max(ins)))
    return [] if note is None else [note]
