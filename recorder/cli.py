"""The recorder's subcommands, mounted into the ``canopycorr`` command: ``record``, ``import``, ``info``.

Thin layers over :mod:`recorder.sources.session`, :mod:`recorder.imports` and :mod:`recorder.info`.
Each returns a process exit code; bad input prints one line naming the problem.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import os
import signal
import sys
import threading
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, NoReturn

from recorder.blas_threads import one_blas_thread
from recorder.stopping import STOP, Interrupted

# The parser's choices, here so that building it imports nothing heavy (the modules that own them
# import numpy, scipy, mcap...); tests/recorder/test_cli.py checks they equal the owners'.
LIDAR_MODELS = ("VLP16", "PuckHiRes", "HDL32E", "VLP32C", "VLS128")  # recorder.imports.pcap.MODELS
INS_PROTOCOLS = ("inertiallabs", "nmea")  # recorder.logformat.INS_PROTOCOLS
COMPRESSIONS = ("lz4", "none", "zstd")  # sorted(recorder.writer.COMPRESSIONS)
EXIT_BAD_INPUT = 2
DEFAULT_VIEW_POINTS = 4000  # replay.live_view.DEFAULT_VIEW_POINTS


class HelpFormatter(argparse.HelpFormatter):
    """Help text with each option's default, when it has one worth saying (not None/False)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            text
            and "%(default)" not in text
            and "default" not in text
            and default not in (None, False, "", argparse.SUPPRESS)
            and action.option_strings
        ):
            shown = ",".join(map(str, default)) if isinstance(default, tuple) else "%(default)s"
            text += f" (default: {shown})"
        return text


def package_version() -> str:
    """canopycorr's version from the installed package's metadata."""
    try:
        return version("canopycorr")
    except PackageNotFoundError:
        return "unknown (not installed)"


def describe_error(error: BaseException) -> str:
    """One line for an error: an OSError as ``file: reason`` (no ``[Errno N]``), else its message."""
    if isinstance(error, OSError) and error.strerror:
        return f"{error.filename}: {error.strerror}" if error.filename else error.strerror
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


def _fail(command: str, problem: str | Exception) -> int:
    text = describe_error(problem) if isinstance(problem, Exception) else problem
    print(f"canopycorr {command}: {text}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _is_input_error(error: BaseException) -> bool:
    """An error the toolkit reports as one line: bad input or a failed output, never a bug."""
    from canopycorr.errors import CanopycorrError  # the package root every error derives from

    return isinstance(error, CanopycorrError | OSError | ValueError)


def run_command(args: argparse.Namespace) -> int:
    """Run a parsed subcommand: stop signals acted on, every error caught once with one prefix.

    ``record`` closes its file itself on a stop signal (callbacks); every other command unwinds
    (:class:`~recorder.stopping.Interrupted`), removing its temporaries, and exits 130 on SIGINT,
    143 on SIGTERM with one line. Before the command loads numpy, BLAS is held to one thread a
    process (:mod:`recorder.blas_threads`).
    """
    one_blas_thread()
    command = args.command
    try:
        if command != "record":
            STOP.raise_on_stop()
        return int(args.func(args))
    except KeyboardInterrupt as exc:
        return _stopped(command, exc.signum if isinstance(exc, Interrupted) else signal.SIGINT)
    except Exception as exc:
        interrupt = interrupt_behind(exc)
        if interrupt is not None:  # e.g. an extension module's init cut short: ImportError
            return _stopped(command, interrupt.signum)
        if not _is_input_error(exc):
            raise
        return _fail(command, exc)


def interrupt_behind(error: BaseException) -> Interrupted | None:
    """The stop signal an error stands for, if any: the :class:`Interrupted` in its chain of causes
    and contexts. A library may turn the KeyboardInterrupt into its own error (a compiled module
    whose initialisation the signal cut short raises ``ImportError: initialization failed``)."""
    seen: set[int] = set()
    todo: list[BaseException] = [error]
    while todo:
        cause = todo.pop()
        if id(cause) in seen:
            continue
        seen.add(id(cause))
        if isinstance(cause, Interrupted):
            return cause
        todo += [e for e in (cause.__cause__, cause.__context__) if e is not None]
    return None


def _stopped(command: str, signum: int) -> int:
    print(
        f"canopycorr {command}: stopped by {signal.Signals(signum).name}; unfinished outputs removed",
        file=sys.stderr,
    )
    return 128 + int(signum)


def cmd_record(a: argparse.Namespace) -> int:
    """``canopycorr record``: a live session until the duration, Ctrl-C or SIGTERM.

    The stop handlers are in before anything slow (the CLI entry installs them first); a signal
    that comes before the file exists is remembered, and the session then closes at once, so a
    stop at any moment leaves a cleanly closed file (or none, when the session never started).
    """
    from recorder import logformat as lf
    from recorder.sources.endpoints import EndpointError, parse_endpoint
    from recorder.sources.session import RecordConfig, RecordingSession, default_status_stream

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
        return _fail("record", e)
    if lidar is None and ins is None:
        return _fail("record", "nothing to record: give --lidar and/or --ins")
    wants_correct = bool(getattr(a, "correct", False))  # the options exist under the canopycorr command
    open_correct = getattr(a, "live_correct", None)  # set by the canopycorr command (replay.live_correct)
    if wants_correct and open_correct is None:
        return _fail("record", "--correct needs the canopycorr command")
    if wants_correct and (lidar is None or ins is None):
        return _fail("record", "--correct needs both --lidar and --ins")
    if not wants_correct and getattr(a, "prescription", None) is not None:
        return _fail("record", "--prescription needs --correct")
    wants_view = a.spawn or a.connect is not None or a.view_rrd is not None
    open_view = getattr(a, "live_view", None)  # set by the canopycorr command (replay.live_view)
    if wants_view and open_view is None:
        return _fail("record", "the live view (--spawn, --connect, --view-rrd) needs the canopycorr command")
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
    correction = open_correct(a, cfg) if wants_correct and open_correct is not None else None
    view = open_view(a) if wants_view and open_view is not None else None  # before the ports are bound
    try:
        session = RecordingSession(cfg, status=None if a.quiet else default_status_stream())
    except (OSError, ValueError) as e:
        if view is not None:
            view.close()
        if correction is not None:
            correction.close()
        return _fail("record", e)
    if view is not None:
        session.add_observer(view)
    if correction is not None:
        session.writer.add_metadata(lf.METADATA_PRESCRIPTION, correction.metadata())
        correction.attach(session.clock, session.submit)
        session.add_observer(correction)
    STOP.closing(f"{cfg.out} (the MCAP summary; the file stays recoverable with info --repair)")
    STOP.on_stop(session.stop)  # wakes the writer loop at once; at once too if a signal came already
    try:
        report = session.run()
    finally:
        if view is not None:
            view.close()
        if correction is not None:
            correction.close()
    st = report.stats
    print(f"wrote {report.path} ({report.seconds:.1f} s, {st.rotations_written} rotations)")
    for ss in st.streams:
        print(
            f"  {ss.name:<9} received {ss.received} written {ss.written} malformed {ss.malformed} "
            f"dropped {ss.dropped} disconnects {ss.disconnects}"
        )
    for note in report.notes:
        print(f"  note: {note}")
    if view is not None:
        print(f"  {view.summary()}")
    if correction is not None:
        print("\n".join(f"  {line}" for line in correction.summary()))
        print(f"  /prescription: {session.prescriptions_written} written")
    if report.write_errors:
        print(
            f"  WRITE ERRORS: {report.write_errors} ({report.last_error}); file readable up to the last flush"
        )
        return 1
    return 0


def cmd_import(a: argparse.Namespace) -> int:
    """``canopycorr import``: a pcap/pcapng capture or a ROS 2 bag into a drive.

    The drive is written under a temporary name beside ``--out`` and renamed only once it is
    complete and closed (:mod:`recorder.atomic`): an interrupted or failed import leaves nothing
    that could pass for a whole drive.
    """
    from recorder.atomic import OutputError, atomic_outputs
    from recorder.imports.pcap import import_pcap
    from recorder.imports.rosbag import import_rosbag
    from recorder.reading import MCAP_MAGIC

    out = Path(a.out)
    with atomic_outputs(out) as (tmp,):
        STOP.closing(f"{tmp} (removed: the import is not complete)")
        if a.pcap:
            r = import_pcap(
                a.pcap,
                tmp,
                model=a.lidar_model,
                ins_csv=a.ins_csv,
                lidar_port=a.lidar_port,
                position_port=a.position_port,
                compression=a.compression,
                progress=not a.quiet,
                site=a.site,
            )
            line = (
                f"wrote {out}: {r.lidar_packets} data packets in {r.rotations} rotations, "
                f"{r.position_packets} position packets, {r.ins_solutions} INS solutions, "
                f"{r.malformed} malformed; model {r.model} ({r.model_source})"
            )
            notes = list(r.notes) + list(r.time_notes)
            write_error = r.write_error
        else:
            b = import_rosbag(
                a.rosbag, tmp, resplit=a.resplit, compression=a.compression, progress=not a.quiet, site=a.site
            )
            line = (
                f"wrote {out}: {b.lidar_packets} packets from {b.scans_read} scans "
                f"({b.rotations} rotations written), {b.ins_solutions} INS solutions"
            )
            notes, write_error = [], None
        if write_error is not None or not _ends_with(tmp, MCAP_MAGIC):  # the writer gave up (disk full)
            reason = (write_error or "not closed").replace(str(tmp), str(out))
            raise OutputError(f"{out}: not written completely ({reason.removeprefix(f'{out}: ')})")
    print(line)
    for n in notes:
        print(f"  note: {n}")
    return 0


def _ends_with(path: Path, magic: bytes) -> bool:
    """Whether ``path`` ends with ``magic`` (an MCAP file whose writer finished it)."""
    with open(path, "rb") as f:
        f.seek(0, 2)
        if f.tell() < len(magic):
            return False
        f.seek(-len(magic), 2)
        return f.read() == magic


def cmd_info(a: argparse.Namespace) -> int:
    """``canopycorr info``: the drive's report, optionally a repaired copy."""
    from recorder.info import drive_info, format_info
    from recorder.reading import repair_drive

    if a.repair and Path(a.repair).resolve() == Path(a.drive).resolve():
        return _fail("info", f"{a.drive}: --repair needs a different output file")
    info = drive_info(a.drive, recover=True if a.recover else None)
    print(format_info(info))
    if a.repair:
        from recorder.atomic import atomic_outputs

        with atomic_outputs(a.repair) as (tmp,):  # a repair cut short leaves no half copy
            counts = repair_drive(a.drive, tmp)
        print(f"repaired copy with a summary: {a.repair} ({sum(counts.values())} messages)")
    return 0


class _DeprecatedAlias(argparse.Action):
    """An old option name that still works, with a note naming the new one."""

    def __init__(self, *args: Any, new: str, **kwargs: Any) -> None:
        self.new = new
        super().__init__(*args, **kwargs)

    def __call__(
        self, parser: argparse.ArgumentParser, ns: argparse.Namespace, values: Any, opt: Any = None
    ) -> None:
        print(f"canopycorr: {opt} is deprecated: use {self.new}", file=sys.stderr)
        setattr(ns, self.dest, values)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``record``, ``import`` and ``info`` to a root parser's subparsers."""
    p = subparsers.add_parser(
        "record", help="record live VLP-16 and INS streams to an MCAP drive", formatter_class=HelpFormatter
    )
    p.add_argument(
        "--out", required=True, help="output drive, e.g. DRIVE.mcap (written in place, crash-safe)"
    )
    p.add_argument(
        "--lidar", help="VLP-16 data socket, udp://HOST:PORT[?source=ADDR] (e.g. udp://0.0.0.0:2368)"
    )
    p.add_argument("--position", help="VLP-16 position socket (default: the lidar host, port 8308)")
    p.add_argument("--no-position", action="store_true", help="do not listen for position packets")
    p.add_argument(
        "--ins", help="INS: serial:///dev/ttyUSB0?baud=460800, pty:///dev/pts/N, udp://H:P, tcp://H:P"
    )
    p.add_argument("--ins-protocol", choices=INS_PROTOCOLS, default="inertiallabs", help="INS byte protocol")
    p.add_argument(
        "--duration", type=float, metavar="S", help="stop after S seconds (default: at Ctrl-C / SIGTERM)"
    )
    p.add_argument("--compression", choices=COMPRESSIONS, default="zstd", help="MCAP chunk compression")
    p.add_argument("--site", default="", help="site name written to the metadata")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    view = p.add_mutually_exclusive_group()
    view.add_argument("--spawn", action="store_true", help="live view: open a Rerun viewer while recording")
    view.add_argument("--connect", default=None, metavar="URL", help="live view: stream to a running viewer")
    view.add_argument("--view-rrd", default=None, metavar="PATH", help="live view: write it to an .rrd")
    p.add_argument(
        "--view-points",
        type=int,
        default=DEFAULT_VIEW_POINTS,
        metavar="N",
        help="live view: about N points of each rotation (every k-th point; the drive keeps all)",
    )
    p.set_defaults(func=cmd_record)

    p = subparsers.add_parser(
        "import",
        help="import a pcap capture or a ROS 2 bag into an MCAP drive",
        formatter_class=HelpFormatter,
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--pcap", help="pcap/pcapng with VLP-16 data (2368) and position (8308) packets")
    src.add_argument("--rosbag", help="ROS 2 bag (directory or .mcap) with velodyne_msgs/msg/VelodyneScan")
    p.add_argument("--out", required=True, help="output drive DRIVE.mcap (appears only once complete)")
    p.add_argument(
        "--lidar-model",
        choices=LIDAR_MODELS,
        default=None,
        help="sensor model, overriding the packets' product id (default: from the packets)",
    )
    p.add_argument(
        "--model",
        choices=LIDAR_MODELS,
        dest="lidar_model",
        action=_DeprecatedAlias,
        new="--lidar-model",
        help=argparse.SUPPRESS,
    )
    p.add_argument("--ins-csv", help="INS solutions as CSV (columns: docs/log-format.md)")
    p.add_argument("--lidar-port", type=int, default=2368, help="pcap: UDP port of the data packets")
    p.add_argument("--position-port", type=int, default=8308, help="pcap: UDP port of the position packets")
    p.add_argument("--resplit", action="store_true", help="rosbag: re-cut rotations at the azimuth wrap")
    p.add_argument("--site", default="", help="site name written to the metadata")
    p.add_argument("--compression", choices=COMPRESSIONS, default="zstd", help="MCAP chunk compression")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_import)

    p = subparsers.add_parser(
        "info", help="topics, counts, rates, gaps and clock offsets of a drive", formatter_class=HelpFormatter
    )
    p.add_argument("drive", help="DRIVE.mcap")
    p.add_argument("--recover", action="store_true", help="stream the records even if a summary exists")
    p.add_argument("--repair", metavar="OUT", help="also write every readable record to OUT with a summary")
    p.set_defaults(func=cmd_info)


def add_version(parser: argparse.ArgumentParser) -> None:
    """``--version``: canopycorr's version from the package metadata."""
    parser.add_argument("--version", action="version", version=f"canopycorr {package_version()}")


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (the same subcommands as ``canopycorr``); stop handlers first."""
    STOP.reset()
    STOP.install()
    try:
        parser = argparse.ArgumentParser(prog="canopycorr", formatter_class=HelpFormatter)
        add_version(parser)
        register(parser.add_subparsers(dest="command", required=True))
        return run_command(parser.parse_args(argv))
    finally:
        STOP.uninstall()


def exit_quickly(code: int) -> NoReturn:
    """End the process with ``code`` once the command has closed its files, without the
    interpreter's teardown (0.5-0.8 s of freeing every object with numpy, scipy and the readers
    loaded): other threads joined, exit handlers run (multiprocessing's, the Rerun SDK's),
    standard streams flushed, then ``os._exit``."""
    for t in threading.enumerate():
        if t is not threading.main_thread() and not t.daemon:
            t.join()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    os._exit(code)


if __name__ == "__main__":
    exit_quickly(main())
