"""Recorder benchmark: live receive + write over real loopback UDP, against the VLP-16 dual-return rate.

1. Real time: 20 s of real VLP-16 packets at 1508/s (+ position packets at 145/s, OPVT at 50 Hz),
   then a burst of 2 s worth at 20x the dual-return rate. Prints the recorder process's CPU use at
   real time and checks zero loss (the 20-second version of the loopback test).
2. Sustained rate: the sender pushes data packets at rising rates; the highest rate with zero loss
   and every packet in the file is printed as a ratio to 1508/s and to a bare receive loop (no
   writing) measured in the same run.

``python -m benchmarks.bench_recorder [--quick]``
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from recorder import logformat as lf
from recorder.reading import open_drive
from recorder.sources.endpoints import parse_endpoint
from recorder.sources.loopback import VLP16_DUAL_RATE_HZ, SendPlan, load_capture, send
from recorder.sources.observer import SessionObserver
from recorder.sources.session import RecordConfig, RecordingSession

REPO_ROOT = Path(__file__).resolve().parents[1]
CAPTURE = (
    REPO_ROOT.parent
    / "shared"
    / "data"
    / "velodyne"
    / "veloview-vlp16"
    / "vlp-16-test-90deg-1-50-frames.pcap"
)


@dataclass(frozen=True)
class RunResult:
    sent: int
    received: int
    in_file: int
    kernel_dropped: int
    send_seconds: float
    write_lag_seconds: float
    """From the sender's last packet until the writer had written every received packet."""
    cpu_fraction: float

    @property
    def written_rate(self) -> float:
        return self.sent / (self.send_seconds + self.write_lag_seconds)


def _sender(port: int, pos_port: int | None, ins_port: int | None, plan: SendPlan) -> subprocess.Popen[str]:
    code = (
        "import json,sys\n"
        "from dataclasses import asdict\n"
        "from recorder.sources.loopback import SendPlan, load_capture, send\n"
        f"d, p = load_capture({str(CAPTURE)!r})\n"
        f"plan = SendPlan({plan.realtime_s!r}, {plan.lidar_rate_hz!r}, {plan.position_rate_hz!r}, "
        f"{plan.ins_rate_hz!r}, {plan.burst_packets!r}, {plan.burst_rate_hz!r})\n"
        f"r = send(d, p, plan, lidar_port={port}, position_port={pos_port!r}, ins_port={ins_port!r})\n"
        "print(json.dumps(asdict(r)), flush=True)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env)


def record_run(
    plan: SendPlan,
    *,
    with_ins: bool,
    cpu_window_s: float | None = None,
    observers: Sequence[SessionObserver] = (),
) -> RunResult:
    """One recording session fed by a sender subprocess; CPU measured over the real-time phase
    (``observers``: e.g. a live view, closed by the caller)."""
    import json

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.mcap"
        cfg = RecordConfig(
            out,
            lidar=parse_endpoint("udp://127.0.0.1:0"),
            position=parse_endpoint("udp://127.0.0.1:0") if with_ins else None,
            ins=parse_endpoint("udp://127.0.0.1:0") if with_ins else None,
        )
        session = RecordingSession(cfg, observers=observers)
        assert session.lidar is not None
        runner = threading.Thread(target=session.run)
        runner.start()
        proc = _sender(
            session.lidar.port,
            session.position.port if session.position else None,
            session.ins.udp_port if session.ins else None,
            plan,
        )
        cpu = 0.0
        if cpu_window_s:
            time.sleep(1.0)
            c0, w0 = time.process_time(), time.monotonic()
            time.sleep(cpu_window_s)
            cpu = (time.process_time() - c0) / (time.monotonic() - w0)
        stdout, _ = proc.communicate(timeout=plan.realtime_s + 120)
        t_sent = time.monotonic()
        report = json.loads(stdout)
        sent = int(report["lidar"])
        end = time.monotonic() + 30
        while session.written("lidar") + session.lidar.kernel_dropped < sent and time.monotonic() < end:
            time.sleep(0.005)
        lag = time.monotonic() - t_sent
        time.sleep(0.2)
        session.stop()
        runner.join(timeout=60)
        with open_drive(out) as d:
            in_file = sum(len(s.packets) for _, s in d.decoded([lf.TOPIC_VELODYNE_PACKETS]))
        return RunResult(
            sent,
            session.lidar.received,
            in_file,
            session.lidar.kernel_dropped,
            float(report["seconds"]),
            lag,
            cpu,
        )


def bare_receive_rate(n: int) -> float:
    """Packets/s of a bare Python recvfrom loop on loopback (no stamping, queueing or writing)."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 32 << 20)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    port = rx.getsockname()[1]
    plan = SendPlan(0.0, 1.0, 0.0, 0.0, n, 1e9)
    env_done = threading.Event()
    got = 0

    def recv() -> None:
        nonlocal got
        try:
            while True:
                rx.recvfrom(2048)
                got += 1
        except TimeoutError:
            env_done.set()

    t = threading.Thread(target=recv)
    t.start()
    data, _ = load_capture(CAPTURE)
    t0 = time.perf_counter()
    send(data, [], plan, lidar_port=port)
    t.join()
    rx.close()
    return got / (time.perf_counter() - t0 - 2.0)


def writer_rates(n: int = 60_000) -> tuple[float, float]:
    """(DriveWriter packets/s, plain mcap.Writer one-message-per-packet/s), zstd, to a temp file."""
    from mcap.writer import Writer

    from recorder.writer import DriveWriter

    data, _ = load_capture(CAPTURE)
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        with DriveWriter(Path(tmp) / "w.mcap", fsync=False) as w:
            for k in range(n):
                w.write_lidar_packet(1_700_000_000_000_000_000 + k * 663_000, data[k % len(data)])
        ours = n / (time.perf_counter() - t)
        t = time.perf_counter()
        with open(Path(tmp) / "b.mcap", "wb") as f:
            b = Writer(f)
            b.start()
            sid = b.register_schema("raw", "", b"")
            cid = b.register_channel("/raw", "raw", sid)
            for k in range(n):
                b.add_message(cid, 1_700_000_000_000_000_000 + k * 663_000, data[k % len(data)], 0)
            b.finish()
        base = n / (time.perf_counter() - t)
    return ours, base


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_recorder")
    p.add_argument("--quick", action="store_true", help="5 s real time instead of 20 s")
    a = p.parse_args(argv if argv is not None else [])
    if not CAPTURE.exists():
        print(f"skipped: real capture not available ({CAPTURE.name} under ../shared/data)")
        return
    ours, base = writer_rates()
    print(
        f"writer alone (zstd, real packets): DriveWriter {ours:,.0f} packets/s vs plain mcap.Writer one "
        f"message per packet {base:,.0f}/s (ratio {ours / base:.2f}); {ours / VLP16_DUAL_RATE_HZ:.0f}x 1508/s"
    )
    rt = 5.0 if a.quick else 20.0
    rate = VLP16_DUAL_RATE_HZ
    print(f"real time: {rt:.0f} s at {rate:.0f} packets/s (+145/s position, 50 Hz OPVT), then a 20x burst")
    r = record_run(
        SendPlan(rt, rate, 145.0, 50.0, int(2 * 20 * rate), 20 * rate), with_ins=True, cpu_window_s=rt - 2.0
    )
    lost = r.sent - r.in_file
    print(
        f"  sent {r.sent}, received {r.received}, in file {r.in_file}, kernel drops {r.kernel_dropped}, "
        f"lost {lost}"
    )
    print(f"  recorder CPU at real time: {100 * r.cpu_fraction:.1f} % of one core")
    bare = bare_receive_rate(60_000)
    print(f"baseline, bare recvfrom loop on loopback: {bare:,.0f} packets/s")
    best = 0.0
    for factor in (10, 20, 40, 60, 80):
        target = factor * rate
        n = int(target * 3.0)
        r = record_run(SendPlan(0.0, 1.0, 0.0, 0.0, n, target), with_ins=False)
        achieved = r.sent / r.send_seconds if r.send_seconds > 0 else 0.0
        ok = r.in_file == r.sent and r.kernel_dropped == 0
        print(
            f"  target {factor:>3}x ({target:8,.0f}/s): sent {r.sent} at {achieved:8,.0f}/s, "
            f"in file {r.in_file}, "
            f"kernel drops {r.kernel_dropped}, writer done {r.write_lag_seconds:.2f} s after the last packet "
            f"(written {r.written_rate:,.0f}/s) -> {'zero loss' if ok else 'LOSS'}"
        )
        if ok:
            best = max(best, min(achieved, r.written_rate))
        else:
            break
    print(
        f"sustained receive+write with zero loss: {best:,.0f} packets/s = {best / rate:.1f}x the VLP-16 "
        f"dual-return rate ({rate:.0f}/s), {best / bare:.2f}x a bare receive loop"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
