"""Live view benchmark: the recorder at its benchmark rate with the view attached (``--view-rrd``).

1. Real time: 20 s (``--quick``: 5 s) of real VLP-16 packets at the dual-return rate 1508/s
   (+145/s position, 50 Hz OPVT) and a 20x burst, recorded once without and once with the view
   writing an .rrd: packets lost (sent minus in the file), kernel drops, the recorder process's CPU,
   and the view's frames offered, dropped (the drop rate) and scans shown.
2. Bursts with the view attached at 10x, 20x and 40x the dual-return rate: zero loss or not, and
   the view's drop rate (a view that cannot keep up drops frames; the file must not lose any).

``python -m benchmarks.bench_live_view [--quick]``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from benchmarks.bench_recorder import CAPTURE, RunResult, record_run
from recorder.sources.loopback import VLP16_DUAL_RATE_HZ, SendPlan
from replay.live_view import DEFAULT_VIEW_POINTS, LiveView, ViewCounts, open_live_recording


def _with_view(
    plan: SendPlan, rrd: Path, *, with_ins: bool, cpu_window_s: float | None
) -> tuple[RunResult, ViewCounts]:
    view = LiveView(open_live_recording(rrd=rrd), points_per_scan=DEFAULT_VIEW_POINTS)
    try:
        r = record_run(plan, with_ins=with_ins, cpu_window_s=cpu_window_s, observers=[view])
    finally:
        counts = view.close()
    return r, counts


def _line(label: str, r: RunResult, c: ViewCounts | None) -> str:
    lost = r.sent - r.in_file
    text = (
        f"  {label}: sent {r.sent}, in file {r.in_file}, kernel drops {r.kernel_dropped}, lost {lost}, "
        f"recorder CPU {100 * r.cpu_fraction:.1f} % of one core"
    )
    if c is not None:
        text += (
            f"; view: {c.offered} frames offered, {c.dropped} dropped ({100 * c.drop_rate:.1f} %), "
            f"{c.scans_shown} scans shown ({c.points_shown / max(c.scans_shown, 1):.0f} points each)"
        )
    return text


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_live_view")
    p.add_argument("--quick", action="store_true", help="5 s real time instead of 20 s")
    a = p.parse_args(argv if argv is not None else [])
    if not CAPTURE.exists():
        print(f"skipped: real capture not available ({CAPTURE.name} under ../shared/data)")
        return
    rt = 5.0 if a.quick else 20.0
    rate = VLP16_DUAL_RATE_HZ
    plan = SendPlan(rt, rate, 145.0, 50.0, int(2 * 20 * rate), 20 * rate)
    print(f"real time: {rt:.0f} s at {rate:.0f} packets/s (+145/s position, 50 Hz OPVT), then a 20x burst")
    with tempfile.TemporaryDirectory() as tmp:
        base = record_run(plan, with_ins=True, cpu_window_s=rt - 2.0)
        print(_line("without the view", base, None))
        r, c = _with_view(plan, Path(tmp) / "rt.rrd", with_ins=True, cpu_window_s=rt - 2.0)
        print(_line("with --view-rrd  ", r, c))
        print(f"  view .rrd: {(Path(tmp) / 'rt.rrd').stat().st_size / 1e6:.1f} MB")
        for factor in (10, 20, 40):
            target = factor * rate
            burst = SendPlan(0.0, 1.0, 0.0, 0.0, int(target * 3.0), target)
            r, c = _with_view(burst, Path(tmp) / f"b{factor}.rrd", with_ins=False, cpu_window_s=None)
            ok = r.in_file == r.sent and r.kernel_dropped == 0
            print(
                _line(f"burst {factor:>2}x {target:8,.0f}/s", r, c) + f" -> {'zero loss' if ok else 'LOSS'}"
            )


if __name__ == "__main__":
    main(sys.argv[1:])
