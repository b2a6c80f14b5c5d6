"""Damaged copies of a simulated drive through info, replay and check: how each command ends.

50 copies of a 30 s site3 drive (seed 1), random bytes flipped (20 with 1 byte, 15 with 8, 15
with 64; seeded), each run through the ``canopycorr`` command in this process. A run ends in a
clean error (exit 2, one line), ok, drift (check's exit 1) or a traceback (an exception escaping
the command). An ok or drift run whose output differs from the intact file's without naming the
damage is counted as *silent*; the others as "same as intact" or "damage reported".

    python -m benchmarks.fuzz_drive [--copies 50] [--seed 0] [--duration 30] [--keep DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

from replay.cli import main

COMMANDS = {
    "info": ["info", "{d}"],
    "info --recover": ["info", "--recover", "{d}"],
    "replay --results": ["replay", "{d}", "--quiet", "--workers", "0", "--results", "{out}/r.parquet"],
    "replay --recover": ["replay", "{d}", "--quiet", "--workers", "0", "--recover"],
    "check --golden": ["check", "{d}", "--golden", "{golden}", "--workers", "0"],
}


def run(argv: list[str]) -> tuple[str, int, str]:
    """(outcome, exit code, output) of one command run in this process."""
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    except SystemExit as e:
        code = int(e.code or 0)
    except BaseException as e:
        return "traceback", -1, f"{type(e).__name__}: {e}"
    text = out.getvalue() + err.getvalue()
    return {0: "ok", 1: "drift", 2: "clean error"}.get(code, f"exit {code}"), code, text


def _essence(command: str, text: str, path: Path) -> str:
    """The part of an output that must match the intact file's (paths and sizes left out)."""
    text = text.replace(str(path), "D")
    if command.startswith("info"):
        return "\n".join(line for line in text.splitlines()[1:])
    return "\n".join(re.sub(r"\S+\.(parquet|csv)", "F", line) for line in text.splitlines())


def flip(raw: bytes, n: int, rng: np.random.Generator) -> bytes:
    b = bytearray(raw)
    for pos in rng.choice(len(b), size=n, replace=False).tolist():
        b[pos] ^= int(rng.integers(1, 256))
    return bytes(b)


def fuzz(
    copies: int, seed: int, duration: float, work: Path, *, verbose: bool = False
) -> dict[str, Counter[str]]:
    from recorder.sim import SimConfig, write_drive

    drive = work / "d.mcap"
    write_drive(SimConfig(site="site3", duration_s=duration, seed=1), drive)
    golden = work / "golden.json"
    assert run(["check", str(drive), "--golden", str(golden), "--update", "--workers", "0"])[1] == 0
    raw = drive.read_bytes()
    fmt = {"d": str(drive), "out": str(work), "golden": str(golden)}
    intact = {c: _essence(c, run([a.format(**fmt) for a in argv])[2], drive) for c, argv in COMMANDS.items()}
    rng = np.random.default_rng(seed)
    sizes = [1] * (copies * 2 // 5) + [8] * (copies * 3 // 10) + [64] * (copies - copies * 7 // 10)
    tally: dict[str, Counter[str]] = {c: Counter() for c in COMMANDS}
    for i, n in enumerate(sizes):
        bad = work / f"bad{i:02d}.mcap"
        bad.write_bytes(flip(raw, n, rng))
        fmt["d"] = str(bad)
        for command, argv in COMMANDS.items():
            outcome, _code, text = run([a.format(**fmt) for a in argv])
            if outcome in ("ok", "drift"):
                if "DAMAGED" in text:
                    outcome = f"{outcome}, damage reported"
                elif _essence(command, text, bad) != intact[command]:
                    outcome = f"{outcome} SILENT"
                else:
                    outcome = f"{outcome}, same as intact"
            tally[command][outcome] += 1
            if not outcome.startswith("ok") or "SILENT" in outcome or verbose:
                last = (text.strip().splitlines() or [""])[-1][:200]
                print(f"  copy {i} ({n} bytes) {command}: {outcome}: {last}", flush=True)
        bad.unlink()
    return tally


def main_(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--copies", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--verbose", action="store_true", help="print every run, not only the failed ones")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tally = fuzz(args.copies, args.seed, args.duration, Path(tmp), verbose=args.verbose)
    kinds = [
        "clean error",
        "ok, same as intact",
        "ok, damage reported",
        "drift, damage reported",
        "drift, same as intact",
        "ok SILENT",
        "drift SILENT",
        "traceback",
    ]
    print(f"| command | runs | {' | '.join(kinds)} |")
    print("|---|---|" + "---|" * len(kinds))
    for command, c in tally.items():
        print(f"| `{command}` | {sum(c.values())} | " + " | ".join(str(c.get(k, 0)) for k in kinds) + " |")


if __name__ == "__main__":
    main_()
