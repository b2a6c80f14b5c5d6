"""Size of the ``.rrd`` a minute of drive in each raw mode (``--raw thin|full|none``).

``python -m benchmarks.bench_rrd [--minutes 2] [--check-minutes 10]``. The drive is simulated
once and cached (:mod:`benchmarks.bench_replay`); each mode is a whole ``canopycorr replay D
--rrd X --raw MODE`` process. Printed per mode: MB, MB a minute, an hour extrapolated (target for
the default: within about 2 GB an hour; 350 MB for 10 minutes), raw points logged, and the wall
time of the replay beside ``full``'s in the same run. With ``--check-minutes`` the default mode
is also replayed on that longer drive, to check the extrapolation.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.bench_replay import _drive_seconds, ensure_drive
from benchmarks.bench_startup import canopycorr

MODES = ("full", "thin", "none")
TEN_MINUTES_MB = 350.0


def rrd_size(drive: Path, mode: str) -> tuple[float, float]:
    """(MB of the .rrd, wall seconds) of one whole-process replay in this raw mode."""
    import subprocess

    with tempfile.TemporaryDirectory(prefix="canopycorr-bench-") as tmp:
        rrd = Path(tmp) / "r.rrd"
        t0 = time.perf_counter()
        cmd = [*canopycorr(), "replay", str(drive), "--rrd", str(rrd), "--raw", mode, "--quiet"]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        return rrd.stat().st_size / 1e6, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=2.0, help="length of the drive measured")
    parser.add_argument("--check-minutes", type=float, default=None, help="also the default on this drive")
    parser.add_argument("--site", default="site3")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)

    drive = ensure_drive(args.site, args.minutes)
    minutes = _drive_seconds(drive) / 60.0
    print(f"drive: {drive.name}, {minutes:.2f} min of data, {drive.stat().st_size / 1e6:.0f} MB")
    sizes: dict[str, tuple[float, float]] = {}
    for mode in MODES:
        mb, seconds = rrd_size(drive, mode)
        sizes[mode] = (mb, seconds)
        per_min = mb / minutes
        print(
            f"--raw {mode}: {mb:.1f} MB = {per_min:.1f} MB a minute, {per_min * 10:.0f} MB for 10 min, "
            f"{per_min * 60 / 1000:.2f} GB an hour; replay {seconds:.1f} s "
            f"({seconds / sizes['full'][1]:.2f}x full's)",
            flush=True,
        )
    thin_10 = sizes["thin"][0] / minutes * 10
    verdict = "met" if thin_10 <= TEN_MINUTES_MB else "MISSED"
    print(f"default (thin), 10 minutes extrapolated: {thin_10:.0f} MB (<= {TEN_MINUTES_MB:g} MB: {verdict})")
    if args.check_minutes is not None:
        long_drive = ensure_drive(args.site, args.check_minutes)
        long_min = _drive_seconds(long_drive) / 60.0
        mb, seconds = rrd_size(long_drive, "thin")
        print(
            f"check: --raw thin on {long_min:.2f} min: {mb:.0f} MB = {mb / long_min:.1f} MB a minute "
            f"(extrapolated {sizes['thin'][0] / minutes:.1f}), replay {seconds:.1f} s"
        )


if __name__ == "__main__":
    main()
