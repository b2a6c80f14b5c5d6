"""Whole-process replay times against a decode-only process, and the replay's fixed costs.

``python -m benchmarks.bench_startup [--repeat 5] [--site site3]``. Two simulated drives (20 s
and 120 s, cached as in :mod:`benchmarks.bench_replay`); for each, in every repetition and in
turn, two processes timed from start to exit, start-up included:

* decode-only: ``python -m benchmarks.bench_replay --pass decode`` (MCAP read + CDR decode +
  velodyne-decoder over every rotation; its imports included);
* the default replay: ``canopycorr replay D --model rigid --rrd X --results R --quiet``.

Printed: each pair's times and ratio (targets: 120 s drive <= 2.0x, 20 s drive <= 2.5x), the
median over the repetitions and the ratio of the fastest of each (on a machine whose speed drifts
between two processes a few seconds apart, the least disturbed runs), with the load average before
and after each pair;
``canopycorr --help``'s wall time; and the 20 s replay's fixed
costs: from process start to the first scan logged, and from the last scan logged to exit (the
same command, run through this module so the logger notes when scans pass); and the 120 s
replay's CPU by process (main, fork server, decoding, tree worker; :mod:`benchmarks.process_cpu`).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.process_cpu import cpu_by_process, replay_roles

DRIVES_S = (20.0, 120.0)
TARGETS = {20.0: 2.5, 120.0: 2.0}


def canopycorr() -> list[str]:
    """The installed ``canopycorr`` script beside this interpreter."""
    return [str(Path(sys.executable).parent / "canopycorr")]


def _wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def replay_cmd(drive: Path, out: Path) -> list[str]:
    """The judged default replay: ``--model rigid --rrd --results`` (``--quiet``: no progress bar)."""
    rrd, results = str(out / "r.rrd"), str(out / "r.parquet")
    return ["replay", str(drive), "--model", "rigid", "--rrd", rrd, "--results", results, "--quiet"]


def load_average() -> str:
    """The 1-minute load average (other work on the machine shows in the wall times)."""
    return f"{os.getloadavg()[0]:.2f}"


def timed_pair(drive: Path) -> tuple[float, float]:
    """(decode-only, default replay) wall seconds, each a whole process."""
    cmd = [sys.executable, "-m", "benchmarks.bench_replay", "--pass", "decode", "--drive", str(drive)]
    decode = _wall(cmd)
    with tempfile.TemporaryDirectory(prefix="canopycorr-bench-") as tmp:
        replay = _wall(canopycorr() + replay_cmd(drive, Path(tmp)))
    return decode, replay


def timed_variant(drive: Path) -> float:
    """Wall seconds of the default replay with the decoding in the main process (as before it
    had a process of its own)."""
    with tempfile.TemporaryDirectory(prefix="canopycorr-bench-") as tmp:
        cmd = [sys.executable, "-m", "benchmarks.bench_startup", "--pass-variant", "--"]
        return _wall(cmd + replay_cmd(drive, Path(tmp)))


def _variant_replay(argv: list[str]) -> None:
    """``canopycorr ARGV`` decoding in the main process (no option of the command sets it)."""
    from replay import cli

    cli.decode_apart = lambda config: config
    sys.argv = ["canopycorr", *argv]
    cli.entry()


def fixed_costs(drive: Path) -> dict[str, float]:
    """Seconds from process start to the first scan logged, and from the last one to exit."""
    with tempfile.TemporaryDirectory(prefix="canopycorr-bench-") as tmp:
        marks = Path(tmp) / "marks.json"
        cmd = [sys.executable, "-m", "benchmarks.bench_startup", "--pass", str(marks), "--"]
        t0 = time.monotonic()
        subprocess.run(cmd + replay_cmd(drive, Path(tmp)), check=True, stdout=subprocess.DEVNULL)
        t_exit = time.monotonic()
        got = json.loads(marks.read_text())
    return {
        "to_first_scan_s": got["first"] - t0,
        "scans_s": got["last"] - got["first"],
        "last_scan_to_exit_s": t_exit - got["last"],
        "total_s": t_exit - t0,
    }


def _marked_replay(marks: Path, argv: list[str]) -> None:
    """``canopycorr ARGV`` with the Rerun logger noting (monotonic clock, shared across processes
    on Linux) when the first and the last scan pass; the marks are written at exit.

    The logger is patched as its module loads (an import hook), so the command imports what it
    would on its own, in its own order: the start-up measured is the command's."""
    import atexit
    import importlib.abc
    import importlib.util
    from importlib.machinery import ModuleSpec
    from types import ModuleType

    seen: dict[str, float] = {}

    def patch(module: ModuleType) -> None:
        scan = module.RerunLogger.scan

        def noted(self: object, scan_: object, distance_m: float) -> None:
            seen.setdefault("first", time.monotonic())
            scan(self, scan_, distance_m)
            seen["last"] = time.monotonic()

        module.RerunLogger.scan = noted

    class Hook(importlib.abc.MetaPathFinder):
        def find_spec(self, name: str, path: object, target: object = None) -> ModuleSpec | None:
            if name != "replay.rerun_log":
                return None
            sys.meta_path.remove(self)
            spec = importlib.util.find_spec(name)
            assert spec is not None and spec.loader is not None
            run_module = spec.loader.exec_module

            def exec_module(module: ModuleType) -> None:
                run_module(module)
                patch(module)

            spec.loader.exec_module = exec_module  # type: ignore[method-assign]
            return spec

    sys.meta_path.insert(0, Hook())
    atexit.register(lambda: marks.write_text(json.dumps(seen)))
    from replay.cli import entry

    sys.argv = ["canopycorr", *argv]
    entry()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="repetitions of each pair")
    parser.add_argument("--site", default="site3")
    parser.add_argument("--variant", action="store_true", help="also time decoding in the main process")
    parser.add_argument("--pass", dest="marks", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--pass-variant", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("rest", nargs="*", help=argparse.SUPPRESS)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.marks is not None:
        _marked_replay(args.marks, args.rest)
        return
    if args.pass_variant:
        _variant_replay(args.rest)
        return

    from benchmarks.bench_replay import ensure_drive
    from benchmarks.bytecode import compile_project

    print(compile_project())
    drives = {s: ensure_drive(args.site, s / 60.0) for s in DRIVES_S}
    help_s = sorted(_wall([*canopycorr(), "--help"]) for _ in range(5))
    print(f"canopycorr --help: median {statistics.median(help_s):.2f} s (min {help_s[0]:.2f} s, 5 runs)")
    pairs: dict[float, list[tuple[float, float]]] = {s: [] for s in DRIVES_S}
    for k in range(args.repeat):
        for s, drive in drives.items():
            before = load_average()
            decode, replay = timed_pair(drive)
            pairs[s].append((decode, replay))
            alt = ""
            if args.variant:
                alt = f", decoding in the main process {timed_variant(drive) / decode:.2f}x"
            print(
                f"  run {k + 1}, {s:g} s drive: decode-only {decode:.2f} s, replay {replay:.2f} s, "
                f"ratio {replay / decode:.2f}x{alt} (load average {before} -> {load_average()})",
                flush=True,
            )
    for s in DRIVES_S:
        ratios = sorted(r / d for d, r in pairs[s])
        decode = statistics.median(d for d, _ in pairs[s])
        replay = statistics.median(r for _, r in pairs[s])
        fastest = min(r for _, r in pairs[s]) / min(d for d, _ in pairs[s])
        print(
            f"{s:g} s drive, whole processes: decode-only {decode:.2f} s, default replay {replay:.2f} s "
            f"(medians); ratio median {statistics.median(ratios):.2f}x, range {ratios[0]:.2f}-"
            f"{ratios[-1]:.2f}x over {len(ratios)} runs (target <= {TARGETS[s]:g}x); fastest replay "
            f"against fastest decode-only {fastest:.2f}x (the least disturbed of each)"
        )
    with tempfile.TemporaryDirectory(prefix="canopycorr-bench-") as tmp:
        wall, procs = cpu_by_process(canopycorr() + replay_cmd(drives[DRIVES_S[-1]], Path(tmp)))
    root = procs[0].pid if procs else 0
    roles = replay_roles(root, procs)
    split = ", ".join(f"{name} {cpu:.2f} s" for name, cpu in roles.items())
    print(
        f"{DRIVES_S[-1]:g} s replay, CPU by process (polled from /proc): {split}; "
        f"all {sum(roles.values()):.2f} s in {wall:.2f} s"
    )
    costs = [fixed_costs(drives[DRIVES_S[0]]) for _ in range(args.repeat)]
    med = {key: statistics.median(c[key] for c in costs) for key in costs[0]}
    print(
        f"{DRIVES_S[0]:g} s replay, fixed costs (median of {len(costs)}): start to first scan "
        f"{med['to_first_scan_s']:.2f} s, scans {med['scans_s']:.2f} s, last scan to exit "
        f"{med['last_scan_to_exit_s']:.2f} s, total {med['total_s']:.2f} s"
    )


if __name__ == "__main__":
    main()
