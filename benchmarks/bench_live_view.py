"""Live view benchmark: the recorder at its benchmark rate with the view attached (``--view-rrd``).

1. Real time: 20 s (``--quick``: 5 s) of real VLP-16 packets at the dual-return rate 1508/s
   (+145/s position, 50 Hz OPVT), recorded once without and once with the view writing an .rrd:
   packets lost (sent minus in the file), kernel drops, the recorder process's CPU, and the view's
   frames offered, dropped (the drop rate), scans shown and skipped above its rate (10/s).
2. The recorder benchmark's plan (the same and a 2 s burst at 20x) with the view.
3. Bursts of 3 s at 10x, 20x and 40x the dual-return rate, without and with the view: zero loss or
   not, and the view's drop rate (a view that cannot keep up drops frames; the file must not).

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
    text = f"  {label}: sent {r.sent}, in file {r.in_file}, kernel drops {r.kernel_dropped}, lost {lost}"
    if r.cpu_fraction:
        text += f", recorder CPU {100 * r.cpu_fraction:.1f} % of one core"
    if c is not None:
        text += (
            f"; view: {c.offered} frames offered, {c.dropped} dropped ({100 * c.drop_rate:.1f} %), "
            f"{c.scans_shown} scans shown ({c.points_shown / max(c.scans_shown, 1):.0f} points each), "
            f"{c.scans_skipped} above the view rate"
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
    with tempfile.TemporaryDirectory() as tmp:
        print(f"real time: {rt:.0f} s at {rate:.0f} packets/s (+145/s position, 50 Hz OPVT)")
        plan = SendPlan(rt, rate, 145.0, 50.0, 0, 0.0)
        print(_line("without the view", record_run(plan, with_ins=True, cpu_window_s=rt - 2.0), None))
        r, c = _with_view(plan, Path(tmp) / "rt.rrd", with_ins=True, cpu_window_s=rt - 2.0)
        print(_line("with --view-rrd  ", r, c))
        print(f"  view .rrd: {(Path(tmp) / 'rt.rrd').stat().st_size / 1e6:.1f} MB")
        print(
            f"the same, then a burst of 2 s worth at 20x ({20 * rate:,.0f}/s): the recorder benchmark's plan"
        )
        plan = SendPlan(rt, rate, 145.0, 50.0, int(2 * 20 * rate), 20 * rate)
        r, c = _with_view(plan, Path(tmp) / "rtb.rrd", with_ins=True, cpu_window_s=rt - 2.0)
        print(_line("with --view-rrd  ", r, c))
        print("bursts of 3 s, data packets only, without and with the view")
        for factor in (10, 20, 40):
            target = factor * rate
            burst = SendPlan(0.0, 1.0, 0.0, 0.0, int(target * 3.0), target)
            for with_view in (False, True):
                counts: ViewCounts | None = None
                if with_view:
                    r, counts = _with_view(
                        burst, Path(tmp) / f"b{factor}.rrd", with_ins=False, cpu_window_s=None
                    )
                else:
                    r = record_run(burst, with_ins=False)
                ok = r.in_file == r.sent and r.kernel_dropped == 0
                label = f"{factor:>2}x {target:6,.0f}/s {'with   ' if with_view else 'without'}"
                print(_line(label, r, counts) + f" -> {'zero loss' if ok else 'LOSS'}")


if __name__ == "__main__":
    main(sys.argv[1:])
