"""The recorder's subcommands, mounted into the ``canopycorr`` command: ``record``, ``import``, ``info``.

Thin layers over :mod:`recorder.sources.session`, :mod:`recorder.imports` and :mod:`recorder.info`.
Each returns a process exit code; bad input prints one line naming the problem.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path
from types import FrameType

from recorder import logformat as lf
from recorder.imports.ins_csv import InsCsvError
from recorder.imports.pcap import MODELS, CaptureError, import_pcap
from recorder.imports.rosbag import BagError, import_rosbag
from recorder.info import drive_info, format_info
from recorder.reading import DriveReadError, repair_drive
from recorder.sources.endpoints import EndpointError, parse_endpoint
from recorder.sources.session import RecordConfig, RecordingSession, default_status_stream
from recorder.writer import COMPRESSIONS


def describe_error(error: Exception) -> str:
    """One line for an error: an OSError as ``file: reason`` (no ``[Errno N]``), else its message."""
    if isinstance(error, OSError) and error.strerror:
        return f"{error.filename}: {error.strerror}" if error.filename else error.strerror
    return str(error) or type(error).__name__


def _fail(problem: str | Exception) -> int:
    text = describe_error(problem) if isinstance(problem, Exception) else problem
    print(f"canopycorr: error: {text}", file=sys.stderr)
    return 2


def cmd_record(a: argparse.Namespace) -> int:
    """``canopycorr record``: a live session until the duration, Ctrl-C or SIGTERM."""
    try:
        lidar = parse_endpoint(a.lidar, default_port=2368) if a.lidar else None
        if a.position:
            position = parse_endpoint(a.position, default_port=8308)
        elif lidar is not None and not a.no_position:
            position = parse_endpoint(f"udp://{lidar.host}:8308", default_port=8308)
            if lidar.source:
                position = parse_endpoint(f"udp://{lidar.host}:8308?source={lidar.source}")
        else:
            position = None
        ins = parse_endpoint(a.ins) if a.ins else None
    except EndpointError as e:
        return _fail(e)
    if lidar is None and ins is None:
        return _fail("nothing to record: give --lidar and/or --ins")
    cfg = RecordConfig(
        Path(a.out),
        lidar=lidar,
        position=position,
        ins=ins,
        ins_protocol=a.ins_protocol,
        duration_s=a.duration,
        compression=a.compression,
        site=a.site,
    )
    # Handlers go in before the file exists, so a Ctrl-C or SIGTERM at any moment finishes it cleanly.
    stop_requested = threading.Event()
    sessions: list[RecordingSession] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop_requested.set()
        for s in sessions:
            s.stop()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            session = RecordingSession(cfg, status=None if a.quiet else default_status_stream())
        except (OSError, ValueError) as e:
            return _fail(e)
        sessions.append(session)
        if stop_requested.is_set():
            session.stop()
        report = session.run()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    st = report.stats
    print(f"wrote {report.path} ({report.seconds:.1f} s, {st.rotations_written} rotations)")
    for ss in st.streams:
        print(
            f"  {ss.name:<9} received {ss.received} written {ss.written} malformed {ss.malformed} "
            f"dropped {ss.dropped} disconnects {ss.disconnects}"
        )
    for note in report.notes:
        print(f"  note: {note}")
    if report.write_errors:
        print(
            f"  WRITE ERRORS: {report.write_errors} ({report.last_error}); file readable up to the last flush"
        )
        return 1
    return 0


def cmd_import(a: argparse.Namespace) -> int:
    """``canopycorr import``: a pcap/pcapng capture or a ROS 2 bag into a drive."""
    try:
        if a.pcap:
            r = import_pcap(
                a.pcap,
                a.out,
                model=a.model,
                ins_csv=a.ins_csv,
                lidar_port=a.lidar_port,
                position_port=a.position_port,
                compression=a.compression,
                progress=not a.quiet,
                site=a.site,
            )
            print(
                f"wrote {r.output}: {r.lidar_packets} data packets in {r.rotations} rotations, "
                f"{r.position_packets} position packets, {r.ins_solutions} INS solutions, "
                f"{r.malformed} malformed; "
                f"model {r.model} ({r.model_source})"
            )
            for n in r.notes + r.time_notes:
                print(f"  note: {n}")
        else:
            b = import_rosbag(
                a.rosbag,
                a.out,
                resplit=a.resplit,
                compression=a.compression,
                progress=not a.quiet,
                site=a.site,
            )
            print(
                f"wrote {b.output}: {b.lidar_packets} packets from {b.scans_read} scans "
                f"({b.rotations} rotations written), {b.ins_solutions} INS solutions"
            )
    except (CaptureError, BagError, InsCsvError, ValueError, OSError) as e:
        return _fail(e)
    return 0


def cmd_info(a: argparse.Namespace) -> int:
    """``canopycorr info``: the drive's report, optionally a repaired copy."""
    if a.repair and Path(a.repair).resolve() == Path(a.drive).resolve():
        return _fail(f"{a.drive}: --repair needs a different output file")
    try:
        info = drive_info(a.drive, recover=True if a.recover else None)
        print(format_info(info))
        if a.repair:
            counts = repair_drive(a.drive, a.repair)
            print(f"repaired copy with a summary: {a.repair} ({sum(counts.values())} messages)")
    except (DriveReadError, OSError) as e:
        return _fail(e)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``record``, ``import`` and ``info`` to a root parser's subparsers."""
    p = subparsers.add_parser("record", help="record live VLP-16 and INS streams to an MCAP drive")
    p.add_argument("--out", required=True, help="output drive, e.g. DRIVE.mcap")
    p.add_argument(
        "--lidar", help="VLP-16 data socket, udp://HOST:PORT[?source=ADDR] (e.g. udp://0.0.0.0:2368)"
    )
    p.add_argument("--position", help="VLP-16 position socket (default: the lidar host, port 8308)")
    p.add_argument("--no-position", action="store_true", help="do not listen for position packets")
    p.add_argument(
        "--ins", help="INS: serial:///dev/ttyUSB0?baud=460800, pty:///dev/pts/N, udp://H:P, tcp://H:P"
    )
    p.add_argument("--ins-protocol", choices=lf.INS_PROTOCOLS, default=lf.PROTOCOL_INERTIALLABS)
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: Ctrl-C / SIGTERM)")
    p.add_argument("--compression", choices=sorted(COMPRESSIONS), default="zstd")
    p.add_argument("--site", default="", help="site name written to the metadata")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.set_defaults(func=cmd_record)

    p = subparsers.add_parser("import", help="import a pcap capture or a ROS 2 bag into an MCAP drive")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--pcap", help="pcap/pcapng with VLP-16 data (2368) and position (8308) packets")
    src.add_argument("--rosbag", help="ROS 2 bag (directory or .mcap) with velodyne_msgs/msg/VelodyneScan")
    p.add_argument("--out", required=True)
    p.add_argument("--model", choices=MODELS, help="sensor model, overriding the packets' product id")
    p.add_argument("--ins-csv", help="INS solutions as CSV (columns: docs/log-format.md)")
    p.add_argument("--lidar-port", type=int, default=2368, help="pcap: UDP port of the data packets")
    p.add_argument("--position-port", type=int, default=8308, help="pcap: UDP port of the position packets")
    p.add_argument("--resplit", action="store_true", help="rosbag: re-cut rotations at the azimuth wrap")
    p.add_argument("--site", default="", help="site name written to the metadata")
    p.add_argument("--compression", choices=sorted(COMPRESSIONS), default="zstd")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_import)

    p = subparsers.add_parser("info", help="topics, counts, rates, gaps and clock offsets of a drive")
    p.add_argument("drive")
    p.add_argument("--recover", action="store_true", help="stream the records even if a summary exists")
    p.add_argument("--repair", metavar="OUT", help="also write every readable record to OUT with a summary")
    p.set_defaults(func=cmd_info)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (the same subcommands as ``canopycorr``)."""
    parser = argparse.ArgumentParser(prog="canopycorr")
    register(parser.add_subparsers(dest="command", required=True))
    a = parser.parse_args(argv)
    return int(a.func(a))


if __name__ == "__main__":
    raise SystemExit(main())
