"""``canopycorr simulate``: write a simulated drive to MCAP, or play it as live sensors."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

from recorder.sim.config import (
    INS_PROTOCOLS,
    RETURN_MODES,
    SITES,
    ClockConfig,
    NoiseConfig,
    SimConfig,
    SimConfigError,
)
from recorder.sim.drive import KIND_INS, KIND_LIDAR, KIND_POSITION, SimulatedDrive
from recorder.sim.record import write_drive
from recorder.sim.stream import (
    START_LINE,
    PtyTarget,
    StreamTargetError,
    Target,
    open_target,
    status_line,
    stream_events,
)

PREFIX = "canopycorr simulate: "
EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXACT_SENSORS = NoiseConfig(
    range_noise_m=0.0,
    dropout_rate=0.0,
    reflectivity_noise=0.0,
    attitude_noise_deg=0.0,
    heading_noise_deg=0.0,
    rtk_error_m=0.0,
    velocity_noise_mps=0.0,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand."""
    p = subparsers.add_parser(
        "simulate", help="simulate an orchard drive: VLP-16 + INS bytes and ground truth, to MCAP or live"
    )
    p.add_argument("--site", choices=SITES, default="site3", help="terrain preset (default site3)")
    p.add_argument("--duration", type=float, default=20.0, help="seconds of driving (default 20)")
    p.add_argument("--seed", type=int, default=0, help="random seed; same seed, same bytes")
    p.add_argument("--out", default=None, help="write the drive (and its truth) to DRIVE.mcap")
    p.add_argument("--rpm", type=float, default=300.0, help="VLP-16 motor speed 300..1200 (default 300)")
    p.add_argument("--return-mode", choices=RETURN_MODES, default="strongest")
    p.add_argument("--ins-rate", type=float, default=50.0, help="INS output rate Hz (default 50)")
    p.add_argument("--ins-protocol", choices=INS_PROTOCOLS, default="inertiallabs")
    p.add_argument("--speed-kmh", type=float, default=4.5)
    p.add_argument("--heading", type=float, default=136.0, help="vehicle heading, deg from north")
    p.add_argument("--spacing", type=float, default=None, help="tree spacing m (default: the site's)")
    p.add_argument(
        "--lidar-clock-offset",
        type=float,
        default=None,
        metavar="S",
        help="free-running VLP-16 clock S seconds off UTC, no PPS (default: PPS-locked)",
    )
    p.add_argument("--host-offset", type=float, default=0.0, metavar="S", help="host clock minus UTC, s")
    p.add_argument("--no-noise", action="store_true", help="exact sensors: no range, attitude or RTK noise")
    p.add_argument("--stream-lidar", default=None, metavar="udp://HOST:PORT", help="send data packets here")
    p.add_argument("--stream-position", default=None, metavar="udp://HOST:PORT", help="position packets")
    p.add_argument("--stream-ins", default=None, metavar="udp://HOST:PORT|pty", help="INS bytes")
    p.add_argument("--rate", type=float, default=1.0, help="N x real time when streaming (0 = no pacing)")
    p.set_defaults(func=run_simulate)


def config_from_args(args: argparse.Namespace) -> SimConfig:
    return SimConfig(
        site=args.site,
        duration_s=args.duration,
        seed=args.seed,
        rpm=args.rpm,
        return_mode=args.return_mode,
        ins_rate_hz=args.ins_rate,
        ins_protocol=args.ins_protocol,
        speed_kmh=args.speed_kmh,
        heading_deg=args.heading,
        tree_spacing_m=args.spacing,
        clock=ClockConfig(
            lidar_pps_locked=args.lidar_clock_offset is None,
            lidar_offset_s=args.lidar_clock_offset or 0.0,
            host_offset_s=args.host_offset,
        ),
        noise=EXACT_SENSORS if args.no_noise else NoiseConfig(),
    )


def run_simulate(args: argparse.Namespace) -> int:
    """Entry point of ``canopycorr simulate``."""
    try:
        config = config_from_args(args)
    except SimConfigError as exc:
        print(f"{PREFIX}{exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    streams = {KIND_LIDAR: args.stream_lidar, KIND_POSITION: args.stream_position, KIND_INS: args.stream_ins}
    if args.out is None and not any(streams.values()):
        print(f"{PREFIX}give --out DRIVE.mcap and/or a --stream-* target", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.out is not None:
        try:
            path = write_drive(config, Path(args.out), progress=True)
        except OSError as exc:
            print(f"{PREFIX}cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, {config.duration_s:g} s on {config.site})")
    if any(streams.values()):
        return _stream(config, streams, args.rate)
    return EXIT_OK


def _stream(config: SimConfig, streams: dict[str, str | None], rate: float) -> int:
    """Precompute the whole drive, announce the start on stderr, stream it; a stop ends it at once."""
    targets: dict[str, Target] = {}
    stop = threading.Event()
    in_main = threading.current_thread() is threading.main_thread()  # signals reach the main thread only
    previous = (
        {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
        if in_main
        else {}
    )
    try:
        for kind, spec in streams.items():
            if spec:
                targets[kind] = open_target(spec)
        for kind, target in targets.items():
            if isinstance(target, PtyTarget):
                print(f"{kind} on pseudo-terminal {target.name}", flush=True)
        print(f"{PREFIX}preparing {config.duration_s:g} s of drive", file=sys.stderr, flush=True)
        t0 = time.monotonic()
        events = [e for e in SimulatedDrive(config).events() if e.kind in targets]
        if stop.is_set():
            print(f"\n{PREFIX}interrupted", file=sys.stderr)
            return EXIT_OK
        print(
            f"{PREFIX}{START_LINE}: {len(events)} packets, {config.duration_s:g} s of drive at "
            f"{rate:g}x (prepared in {time.monotonic() - t0:.1f} s)",
            file=sys.stderr,
            flush=True,
        )
        report = stream_events(events, targets, rate=rate, status=status_line, warn=_warn, stop=stop)
    except (StreamTargetError, OSError) as exc:
        print(f"{PREFIX}{exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        for target in targets.values():
            target.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    sys.stderr.write("\n")
    if report.stopped:
        print(f"{PREFIX}interrupted", file=sys.stderr)
    print(
        f"sent {report.sent} in {report.wall_s:.1f} s "
        f"(drive {report.drive_s:.1f} s, max lag {report.max_lag_s * 1e3:.0f} ms)"
    )
    print(f"dropped {report.dropped}")
    return EXIT_OK


def _warn(text: str) -> None:
    sys.stderr.write(f"\n{PREFIX}warning: {text}\n")
    sys.stderr.flush()
