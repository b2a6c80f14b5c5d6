"""Run every benchmark: ``python -m benchmarks`` (or ``make bench``).

Each module prints its figures beside a baseline measured in the same run; pass module names to
run a subset, e.g. ``python -m benchmarks core sim``.
"""

from __future__ import annotations

import importlib
import sys
import time

BENCHMARKS = (
    "core",
    "boundary",
    "sim",
    "recorder",
    "live_view",
    "replay",
    "rrd",
    "startup",
    "live_twin",
    "live_correct",
    "batch",
    "prescription",
)


def main(argv: list[str] | None = None) -> int:
    names = (argv if argv is not None else sys.argv[1:]) or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        print(f"unknown benchmark(s): {', '.join(unknown)}; choose from {', '.join(BENCHMARKS)}")
        return 2
    for name in names:
        print(f"\n=== benchmarks.bench_{name} ===", flush=True)
        start = time.perf_counter()
        module = importlib.import_module(f"benchmarks.bench_{name}")
        sys.argv = [f"benchmarks.bench_{name}"]  # each module parses its own options
        module.main()
        print(f"(bench_{name} took {time.perf_counter() - start:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
