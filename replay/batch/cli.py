"""``canopycorr batch replay|check DRIVES...``: the command over :mod:`replay.batch.fleet`.

Parsing only; nothing heavy is imported until a handler runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INTERRUPTED = 130
DRIFT_LIMIT = 60


def _engine_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("drives", nargs="+", metavar="DRIVES", help="drive files, folders (every *.mcap) or globs")
    p.add_argument(
        "--engine",
        choices=("local", "ray"),
        default="local",
        help="local: worker processes on this machine (default); "
        "ray: Ray tasks (pip install 'canopycorr[ray]')",
    )
    p.add_argument(
        "--address",
        default=None,
        help="with --engine ray: join this Ray cluster (default: start a local one)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="drives at once (default: cores / (workers + 1)); with ray and no address, the local "
        "instance gets N x (workers + 1) cores",
    )
    p.add_argument(
        "--retries", type=int, default=2, metavar="N", help="reruns of a drive whose worker process died"
    )
    p.add_argument("--quiet", action="store_true", help="no status line")


def register(sub: Any) -> None:
    """Mount ``batch replay`` and ``batch check`` on the ``canopycorr`` command."""
    from replay.options import add_replay_options

    batch = sub.add_parser("batch", help="replay or check many drives in one command, locally or on Ray")
    bsub = batch.add_subparsers(dest="batch_command", metavar="COMMAND")
    bsub.required = True

    r = bsub.add_parser(
        "replay", help="replay every drive into one folder of results, summary and .rrd files"
    )
    _engine_options(r)
    r.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_replay_options(r)
    _workers_help(r)
    r.set_defaults(func=_batch_replay)

    c = bsub.add_parser("check", help="check every drive against its golden file G/<name>.json")
    _engine_options(c)
    c.add_argument("--golden-dir", required=True, metavar="G", help="folder of golden files, one per drive")
    c.add_argument("--update", action="store_true", help="write the golden files (new ones take the options)")
    c.add_argument("--out", default=None, metavar="DIR", help="also write drifts.csv and failures.csv here")
    add_replay_options(c)
    _workers_help(c)
    c.set_defaults(func=_batch_check)


def _workers_help(p: argparse.ArgumentParser) -> None:
    for action in p._actions:
        if action.dest == "workers":
            action.help = (
                "tree worker processes per drive (default 0: in a batch the drives are the parallelism); "
                "each drive reserves workers + 1 cores"
            )


def _settings(args: argparse.Namespace) -> Any:
    from replay.batch.fleet import BatchSettings

    return BatchSettings(
        engine=args.engine,
        address=args.address,
        jobs=args.jobs,
        retries=args.retries,
        progress=not args.quiet,
    )


def _config(args: argparse.Namespace) -> Any:
    """The replay options; in a batch the drives are the parallelism: no tree workers by default."""
    from replay.options import replay_config

    if args.workers is None:
        args.workers = 0
    return replay_config(args)


def _batch_replay(args: argparse.Namespace) -> int:
    from replay.batch.fleet import batch_replay

    report = batch_replay(args.drives, Path(args.out), _config(args), _settings(args))
    print(report.text())
    if report.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_FAILED if report.failed else EXIT_OK


def drift_lines(report: Any, limit: int = DRIFT_LIMIT) -> list[str]:
    """The corpus's drift table, each row named by its drive."""
    drifted = [(o.name, d) for o in report.outcomes for d in o.drifts]
    if not drifted:
        return []
    from replay.check import drift_report

    width = max(5, *(len(name) for name, _ in drifted))
    head = f"{'drive':<{width}} " + drift_report([]).splitlines()[0]
    lines = [head, "-" * len(head)] + [f"{name:<{width}} {d.line()}" for name, d in drifted[:limit]]
    if len(drifted) > limit:
        lines.append(f"... and {len(drifted) - limit} more")
    return lines


def _batch_check(args: argparse.Namespace) -> int:
    from replay.batch.fleet import batch_check

    report = batch_check(
        args.drives,
        Path(args.golden_dir),
        update=args.update,
        config=_config(args),
        recover=args.recover,
        settings=_settings(args),
        out_dir=None if args.out is None else Path(args.out),
    )
    for o in report.outcomes:
        golden = Path(args.golden_dir) / f"{o.name}.json"
        if not o.ok:
            print(f"{o.name}: FAILED: {o.error}")
        elif o.updated:
            print(f"{o.name}: wrote {golden} ({o.rows} rows)")
        elif o.drifts:
            print(f"{o.name}: {len(o.drifts)} value(s) drifted from {golden}")
        else:
            print(f"{o.name}: {o.rows} rows match {golden}")
    lines = drift_lines(report)
    if lines:
        print("\n".join(["", *lines]))
    for p in report.files:
        print(f"wrote {p}")
    if report.interrupted:
        print(f"interrupted: {len(report.unfinished)} drive(s) not checked")
        return EXIT_INTERRUPTED
    bad = report.failed or any(o.drifts for o in report.outcomes)
    return EXIT_FAILED if bad else EXIT_OK
