"""The ``canopycorr`` command: replay, check and demo here; record/import/info and simulate mounted.

A thin layer over the library: parse, call, print. Bad input ends in one line naming the problem
(exit 2), never a traceback; every error is caught once (:func:`recorder.cli.run_command`) with
the prefix ``canopycorr COMMAND:``. The stop handlers go in first (:mod:`recorder.stopping`), and
building the parser imports nothing heavy: each subcommand loads the libraries it needs, so
``canopycorr --help`` answers at once. SIGINT ends a command with exit code 130, SIGTERM with 143,
one line and no traceback, its unfinished outputs removed.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from recorder.cli import HelpFormatter, add_version, exit_quickly, run_command
from recorder.cli import register as register_recorder
from recorder.stopping import STOP
from replay.live_options import add_correct_options
from replay.options import add_replay_options, given_options, replay_config
from replay.prescription_options import add_prescription_options, prescription_config_from_args
from replay.raw_mode import DEFAULT_RAW, RAW_MODES, raw_rule

if TYPE_CHECKING:
    from replay.config import ReplayConfig

EXIT_OK = 0
EXIT_DRIFT = 1
EXIT_BAD_INPUT = 2
DEMO_SITE = "site3"
DEMO_DURATION_S = 20.0
DEMO_SEED = 7
#: The options of :func:`replay.prescription_options.add_prescription_options`.
PRESCRIPTION_OPTIONS = ("--slice", "--sections", "--rate-table", "--lead-ms")
#: ``replay.prescription_stage.POSES``, named without importing it (tested).
PRESCRIPTION_POSES = ("arrival", "predicted")
NO_OUTPUT_WARNING = (
    "canopycorr replay: warning: no output asked for (--rrd, --spawn, --connect, --results, "
    "--summary, --prescription-out): nothing will be written"
)


def decode_apart(config: ReplayConfig) -> ReplayConfig:
    """Beside tree workers the decoding runs in a process of its own too: this process (Rerun
    logging, bands, tree finding) is then no longer the bound (benchmarks/README.md)."""
    return replace(config, decode_in_worker=True)


def _replay(args: argparse.Namespace) -> int:
    if args.workers is None or args.workers > 0:
        from replay.process_context import start_fork_server

        start_fork_server()  # the workers' imports, on the other core while this one imports
    from recorder.startup import imports_frozen
    from replay.errors import ReplayInputError

    with imports_frozen():  # the replay's modules (Rerun's come later, after the decoding starts)
        config = replay_config(args)
        from replay.run import replay_drive
    prescription = None  # the options checked before any process starts
    given = [o for o in PRESCRIPTION_OPTIONS if getattr(args, o.lstrip("-").replace("-", "_")) is not None]
    if args.prescription_pose != PRESCRIPTION_POSES[0]:
        given.append("--prescription-pose")
    if given and args.prescription_out is None:
        raise ReplayInputError(
            f"{', '.join(given)}: only with --prescription-out (how prescriptions are made)"
        )
    if args.prescription_out is not None:
        prescription = prescription_config_from_args(
            args, distances_m=config.distances_m, models=config.models
        )
    if config.workers:
        config = decode_apart(config)
    if args.rrd is not None:
        # The SDK's own log lines about a failing file sink would repeat the one-line error.
        os.environ.setdefault("RUST_LOG", "off")
    outputs = (args.rrd, args.connect, args.results, args.summary, args.prescription_out)
    silent = not args.spawn and all(o is None for o in outputs)
    files = replay_drive(
        Path(args.drive),
        config,
        rrd=args.rrd,
        spawn=args.spawn,
        connect=args.connect,
        results=args.results,
        summary=args.summary,
        progress=not args.quiet,
        on_ready=(lambda: print(NO_OUTPUT_WARNING, file=sys.stderr)) if silent else None,
        raw=args.raw,
        prescription=prescription,
        prescription_out=args.prescription_out,
        prescription_pose=args.prescription_pose,
    )
    print(files.report())
    return EXIT_OK


def _check(args: argparse.Namespace) -> int:
    from replay.check import check_drive, check_results, drift_report
    from replay.engine import default_workers
    from replay.errors import ReplayError

    if (args.drive is None) == (args.results is None):
        raise ReplayError("check needs either DRIVE.mcap (replayed) or --results R.parquet (read), not both")
    source = args.drive if args.drive is not None else args.results
    if args.results is not None and args.update:
        raise ReplayError("check --update replays a drive; it cannot rewrite a golden file from --results")
    if args.results is not None:
        result = check_results(args.results, args.golden)
    else:
        workers = default_workers() if args.workers is None else args.workers
        result = check_drive(
            args.drive,
            args.golden,
            update=args.update,
            recover=args.recover,
            workers=workers,
            options=given_options(args),
        )
    for line in result.damaged:
        print(f"{source}: DAMAGED: {line}", file=sys.stderr)
    if result.updated:
        print(f"wrote {args.golden} ({result.rows} rows)")
        return EXIT_OK
    if result.drive_note:
        print(f"{source}: {result.drive_note}")
    if result.settings:
        print(f"{source}: settings differ from {args.golden}; values not compared")
        print("\n".join(f"  {line}" for line in result.settings))
        return EXIT_DRIFT
    if result.drifts:
        print(f"{source}: {len(result.drifts)} value(s) drifted from {args.golden}")
        print(drift_report(result.drifts))
        return EXIT_DRIFT
    print(f"{source}: {result.rows} rows match {args.golden}")
    return EXIT_OK


def _demo(args: argparse.Namespace) -> int:
    from replay.run import run_demo

    print(run_demo(Path(args.out), duration_s=args.duration, seed=args.seed, site=args.site))
    return EXIT_OK


SIMULATE_HELP = "simulate an orchard drive: VLP-16 + INS bytes and ground truth, to MCAP or live"


def _simulate_on_demand(args: argparse.Namespace) -> int:
    """``simulate`` when the parser was built without it: parse again with the simulator's own."""
    return int(main(["simulate", *args.rest]))


def _mount_simulate(sub: argparse._SubParsersAction, *, full: bool) -> None:
    """The simulator's subcommand: its own parser (heavy imports) only when it is the command."""
    if full:
        try:
            from recorder.sim import cli as sim_cli
        except ImportError:
            return
        sim_cli.register(sub)
        return
    p = sub.add_parser("simulate", help=SIMULATE_HELP, add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=_simulate_on_demand)


def _live_view(args: argparse.Namespace) -> Any:
    """``record``'s live view (replay.live_view, loaded only when a view is asked for)."""
    from replay.live_view import live_view_from_args

    return live_view_from_args(args)


def _live_correct(args: argparse.Namespace, record: Any) -> Any:
    """``record --correct``'s live correction (replay.live_correct, loaded only when asked for)."""
    from replay.live_start import live_correction_from_args

    return live_correction_from_args(args, record)


def _command_of(argv: Sequence[str] | None) -> str | None:
    """The subcommand named in ``argv`` (the first word that is no option), if any."""
    words = list(sys.argv[1:] if argv is None else argv)
    return next((w for w in words if not w.startswith("-")), None)


def build_parser(argv: Sequence[str] | None = ()) -> argparse.ArgumentParser:
    """The ``canopycorr`` parser; the simulator's options are read only when ``argv`` asks for
    ``simulate`` (its module pulls in the whole simulator)."""
    parser = argparse.ArgumentParser(
        prog="canopycorr",
        description="LiDAR canopy correction for orchard sprayers on uneven terrain.",
        formatter_class=HelpFormatter,
    )
    add_version(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    register_recorder(sub)
    sub.choices["record"].set_defaults(live_view=_live_view, live_correct=_live_correct)
    add_correct_options(sub.choices["record"])
    _mount_simulate(sub, full=_command_of(argv) == "simulate")
    from replay.batch.cli import register as register_batch  # light: the engines load when run

    register_batch(sub)

    p = sub.add_parser(
        "replay",
        help="replay a drive: corrected canopies to Rerun and results tables",
        formatter_class=HelpFormatter,
    )
    p.add_argument("drive", help="DRIVE.mcap")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--rrd", default=None, help="write the Rerun recording to this .rrd")
    out.add_argument("--spawn", action="store_true", help="open a Rerun viewer")
    out.add_argument("--connect", default=None, metavar="URL", help="stream to a running viewer")
    p.add_argument("--results", default=None, help="results table OUT.parquet (and OUT.csv)")
    p.add_argument("--summary", default=None, help="per-model summary OUT.json")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--raw",
        choices=RAW_MODES,
        default=DEFAULT_RAW,
        help=f"raw scans in the recording: thin = {raw_rule('thin')} (a tenth of the points; an "
        f"hour within 2 GB), full = {raw_rule('full')}, none = {raw_rule('none')}",
    )
    add_replay_options(p)
    spray = p.add_argument_group("spray prescriptions (docs/prescription.md)")
    spray.add_argument(
        "--prescription-out",
        default=None,
        metavar="P.parquet",
        help="prescriptions per slice, nozzle and model to P.parquet (and P.csv); spray scores in --summary",
    )
    spray.add_argument(
        "--prescription-pose",
        choices=PRESCRIPTION_POSES,
        default=PRESCRIPTION_POSES[0],
        help="the INS pose each prescription is made with: at the nozzle's actual arrival, or "
        "predicted as live from the INS samples --lead-ms before it (velocities over 0.2 s)",
    )
    add_prescription_options(spray)
    p.set_defaults(func=_replay)

    c = sub.add_parser(
        "check",
        help="replay headless (or read --results) and compare with a golden file; options given "
        "override the golden file's settings",
        formatter_class=HelpFormatter,
    )
    c.add_argument("drive", nargs="?", default=None, help="DRIVE.mcap")
    c.add_argument("--golden", required=True, help="GOLDEN.json")
    c.add_argument("--results", default=None, help="compare this results file instead of replaying")
    c.add_argument("--update", action="store_true", help="rewrite the golden file from this replay")
    add_replay_options(c, defaults=False)
    c.set_defaults(func=_check)

    d = sub.add_parser(
        "demo",
        help="simulate a short site3 drive, replay it, write everything to --out",
        formatter_class=HelpFormatter,
    )
    d.add_argument("--out", required=True, help="output folder")
    d.add_argument("--site", default=DEMO_SITE, help=argparse.SUPPRESS)
    d.add_argument("--duration", type=float, default=DEMO_DURATION_S, metavar="S", help="seconds of drive")
    d.add_argument("--seed", type=int, default=DEMO_SEED, help="simulation seed")
    d.set_defaults(func=_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """The ``canopycorr`` entry: stop handlers first, then parse (light), then the command."""
    STOP.reset()
    STOP.install()
    try:
        args = build_parser(argv).parse_args(list(argv) if argv is not None else None)
        return run_command(args)
    finally:
        STOP.uninstall()


def entry() -> None:
    """The installed ``canopycorr`` script: :func:`main`, then a quick exit (see
    :func:`recorder.cli.exit_quickly`)."""
    exit_quickly(main())


__all__ = ["build_parser", "entry", "main"]
