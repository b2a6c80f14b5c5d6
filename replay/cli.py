"""The ``canopycorr`` command: replay, check and demo here; record/import/info and simulate mounted.

A thin layer over the library: parse, call, print. Bad input ends in one line naming the problem
(exit 2), never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from canopycorr.correction import MODEL_NAMES
from canopycorr.errors import CanopycorrError

EXIT_OK = 0
EXIT_DRIFT = 1
EXIT_BAD_INPUT = 2
DEMO_SITE = "site3"
DEMO_DURATION_S = 20.0
DEMO_SEED = 7


def _distances(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--distances must be comma-separated metres, got {text!r}"
        ) from None
    if not values or any(v <= 0 for v in values):
        raise argparse.ArgumentTypeError(f"--distances must be positive metres, got {text!r}")
    return values


def _models(text: str) -> tuple[str, ...]:
    if text == "all":
        return tuple(MODEL_NAMES)
    models = tuple(m.strip() for m in text.split(",") if m.strip())
    bad = [m for m in models if m not in MODEL_NAMES]
    if not models or bad:
        raise argparse.ArgumentTypeError(
            f"--model must be one of {', '.join(MODEL_NAMES)} or all, got {text!r}"
        )
    return models


def _add_replay_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--model", type=_models, default=("paper",), help="paper (default), so3, rigid, a list or all"
    )
    p.add_argument("--distances", type=_distances, default=(2.44, 4.88, 7.32), help="sensor-to-nozzle metres")
    p.add_argument("--start", type=float, default=None, metavar="S", help="seconds after the first scan")
    p.add_argument("--end", type=float, default=None, metavar="S", help="seconds after the first scan")
    p.add_argument("--recover", action="store_true", help="read a file that lost its summary")
    p.add_argument("--deskew", action="store_true", help="move every point to the reference time")
    p.add_argument("--lidar-model", default=None, help="override the sensor model (e.g. VLP16)")
    p.add_argument(
        "--boundary-thin",
        type=float,
        default=None,
        metavar="M",
        help="thin the points to M-metre cells before each boundary: faster, not MATLAB's outline",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="tree worker processes (default: cores - 1; the main process runs trees too when they "
        "are busy; 0: all in this process)",
    )


def _config(args: argparse.Namespace) -> Any:
    from replay.engine import ReplayConfig, default_workers
    from replay.reader import TimeRange

    return ReplayConfig(
        models=args.model,
        distances_m=args.distances,
        window=TimeRange(args.start, args.end),
        recover=args.recover,
        deskew=args.deskew,
        lidar_model=args.lidar_model,
        boundary_thin_m=args.boundary_thin,
        workers=default_workers() if args.workers is None else args.workers,
    )


def _replay(args: argparse.Namespace) -> int:
    from replay.run import replay_drive

    outputs = replay_drive(
        Path(args.drive),
        _config(args),
        rrd=args.rrd,
        spawn=args.spawn,
        connect=args.connect,
        results=args.results,
        summary=args.summary,
        progress=not args.quiet,
    )
    print(outputs.report())
    return EXIT_OK


def _check(args: argparse.Namespace) -> int:
    from replay.check import check_drive, drift_report
    from replay.engine import default_workers

    workers = default_workers() if args.workers is None else args.workers
    result = check_drive(args.drive, args.golden, update=args.update, recover=args.recover, workers=workers)
    if result.updated:
        print(f"wrote {args.golden} ({result.rows} rows)")
        return EXIT_OK
    if result.drifts:
        print(f"{args.drive}: {len(result.drifts)} value(s) drifted from {args.golden}")
        print(drift_report(result.drifts))
        return EXIT_DRIFT
    print(f"{args.drive}: {result.rows} rows match {args.golden}")
    return EXIT_OK


def _demo(args: argparse.Namespace) -> int:
    from replay.run import run_demo

    print(run_demo(Path(args.out), duration_s=args.duration, seed=args.seed, site=args.site))
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="canopycorr", description="LiDAR canopy correction for orchard sprayers on uneven terrain."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in ("recorder.cli", "recorder.sim.cli", "replay.batch.cli"):
        try:
            mounted = importlib.import_module(module)
        except ImportError:
            continue
        register = getattr(mounted, "register", None)
        if register is not None:
            register(sub)

    p = sub.add_parser("replay", help="replay a drive: corrected canopies to Rerun and results tables")
    p.add_argument("drive", help="DRIVE.mcap")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--rrd", default=None, help="write the Rerun recording to this .rrd")
    out.add_argument("--spawn", action="store_true", help="open a Rerun viewer")
    out.add_argument("--connect", default=None, metavar="URL", help="stream to a running viewer")
    p.add_argument("--results", default=None, help="results table OUT.parquet (and OUT.csv)")
    p.add_argument("--summary", default=None, help="per-model summary OUT.json")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_replay_options(p)
    p.set_defaults(func=_replay)

    c = sub.add_parser("check", help="replay headless and compare with a golden file")
    c.add_argument("drive", help="DRIVE.mcap")
    c.add_argument("--golden", required=True, help="GOLDEN.json")
    c.add_argument("--update", action="store_true", help="rewrite the golden file from this replay")
    c.add_argument("--recover", action="store_true", help="read a file that lost its summary")
    c.add_argument("--workers", type=int, default=None, help="tree worker processes")
    c.set_defaults(func=_check)

    d = sub.add_parser("demo", help="simulate a short site3 drive, replay it, write everything to --out")
    d.add_argument("--out", required=True, help="output folder")
    d.add_argument("--site", default=DEMO_SITE, help=argparse.SUPPRESS)
    d.add_argument("--duration", type=float, default=DEMO_DURATION_S, help="seconds of drive")
    d.add_argument("--seed", type=int, default=DEMO_SEED, help="simulation seed")
    d.set_defaults(func=_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print("canopycorr: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError, CanopycorrError) as exc:  # every input error of the toolkit is a ValueError
        print(f"canopycorr {args.command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


__all__ = ["build_parser", "main", "replace"]
