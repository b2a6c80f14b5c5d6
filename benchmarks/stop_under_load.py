"""Do live recorders stop when told, with both cores busy? ``python -m benchmarks.stop_under_load``.

The judgement of a recorder that would not stop (a timed queue wait that a signal turned into a
wait forever while the sensor was silent): with every core loaded by busy loops, N recorders
(``canopycorr record`` as ``python -m recorder.cli``) receive packets on 127.0.0.1, go silent,
and each gets SIGTERM or SIGINT at a random moment of its silence. Printed: how many exited
within the limit (3 s) and how many files closed cleanly (summary and close record present,
every packet sent written). The same harness runs, smaller, in tests/recorder/test_stop.py.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import platform
import random
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CAPTURE = ROOT.parent / "shared" / "data" / "velodyne" / "rust-lidar-utils" / "velodyne_example.pcap"
EXIT_LIMIT_S = 3.0
PACKETS_EACH = 40
_SYS_TGKILL = {"x86_64": 234, "aarch64": 131}
_BUSY = "while True: pass"


@dataclass(frozen=True)
class StopOutcome:
    """How one recorder ended after its stop signal."""

    out: Path
    signal: str
    silent_s: float  # how long it had been silent when signalled
    exit_s: float | None  # seconds from the signal to its exit (None: still alive at the limit)
    returncode: int | None
    clean: bool  # summary and close record present, every packet written
    note: str = ""

    @property
    def ok(self) -> bool:
        return self.exit_s is not None and self.exit_s <= EXIT_LIMIT_S and self.clean and self.returncode == 0


@contextlib.contextmanager
def loaded_cores(n: int | None = None) -> Iterator[list[subprocess.Popen[bytes]]]:
    """``n`` busy-loop processes (default: one per core) for the block; always killed after it."""
    procs: list[subprocess.Popen[bytes]] = []
    try:
        for _ in range(n if n is not None else os.cpu_count() or 1):
            procs.append(subprocess.Popen([sys.executable, "-c", _BUSY]))
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(timeout=10)


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def start_recorder(out: Path, port: int, log: Path) -> subprocess.Popen[bytes]:
    """``record --lidar udp://127.0.0.1:PORT`` as a child process, its output to ``log``."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "recorder.cli", "record", "--out", str(out), "--lidar"]
    cmd += [f"udp://127.0.0.1:{port}", "--no-position", "--quiet", "--compression", "none"]
    with open(log, "wb") as f:
        return subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)


def signal_main_thread(pid: int, signum: int) -> None:
    """The signal to the process's main thread itself (tgkill), else to the process."""
    number = _SYS_TGKILL.get(platform.machine())
    if sys.platform == "linux" and number is not None:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.syscall(number, pid, pid, signum) == 0:
            return
    os.kill(pid, signum)


def forced_stop(pid: int, signum: int = signal.SIGTERM, stopped_s: float = 0.3) -> None:
    """The issue's reproduction: SIGSTOP, the signal to the main thread, wait, SIGCONT (the
    signal then lands past the deadline of whatever timed wait the main thread was in)."""
    os.kill(pid, signal.SIGSTOP)
    try:
        signal_main_thread(pid, signum)
        time.sleep(stopped_s)
    finally:
        os.kill(pid, signal.SIGCONT)


def closed_cleanly(out: Path, packets: int) -> tuple[bool, str]:
    """Whether the drive has its summary and close record and holds every packet sent."""
    from recorder import logformat as lf
    from recorder.reading import DriveReadError, open_drive

    try:
        with open_drive(out) as d:
            if not d.has_summary or lf.METADATA_CLOSE not in d.metadata():
                return False, "no summary or close record"
            got = d.message_counts().get(lf.TOPIC_VELODYNE_PACKETS, 0)
            written = sum(len(sc.packets) for _, sc in d.decoded([lf.TOPIC_VELODYNE_PACKETS]))
    except (DriveReadError, OSError) as e:
        return False, str(e)
    if written != packets:
        return False, f"{written} of {packets} packets in {got} rotations"
    return True, ""


def stop_trial(
    n: int,
    packets: Sequence[bytes],
    workdir: Path,
    *,
    seed: int = 0,
    start_timeout_s: float = 120.0,
    forced: bool = False,
) -> list[StopOutcome]:
    """``n`` recorders: packets, silence, a stop signal at a random moment; how each ended.

    ``forced``: every signal goes the issue's forced way (:func:`forced_stop`). Every child is
    killed at the end, whatever happened.
    """
    rng = random.Random(seed)
    procs: list[subprocess.Popen[bytes]] = []
    outs = [workdir / f"rec{k:02d}.mcap" for k in range(n)]
    try:
        ports = []
        for k, out in enumerate(outs):
            ports.append(free_udp_port())
            procs.append(start_recorder(out, ports[-1], workdir / f"rec{k:02d}.log"))
        deadline = time.monotonic() + start_timeout_s
        while not all(o.exists() and o.stat().st_size > 0 for o in outs):  # each session is up
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                raise RuntimeError(f"recorders did not start within {start_timeout_s:g} s: see {workdir}")
            time.sleep(0.05)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for i in range(PACKETS_EACH):
                for port in ports:
                    s.sendto(packets[i % len(packets)], ("127.0.0.1", port))
                time.sleep(0.002)
        silent_from = time.monotonic()
        plan = sorted(
            (silent_from + rng.uniform(0.1, 2.0), k, rng.choice((signal.SIGTERM, signal.SIGINT)))
            for k in range(n)
        )
        sent: dict[int, tuple[float, int]] = {}
        ended: dict[int, float] = {}
        while len(ended) < n:
            now = time.monotonic()
            for at, k, signum in plan:
                if k not in sent and at <= now:
                    if forced:
                        forced_stop(procs[k].pid, signum)
                    else:
                        procs[k].send_signal(signum)
                    sent[k] = (time.monotonic(), signum)
            for k, p in enumerate(procs):
                if k not in ended and p.poll() is not None:
                    ended[k] = time.monotonic()
            if all(k in sent and now - sent[k][0] > EXIT_LIMIT_S + 2.0 for k in range(n) if k not in ended):
                break  # the rest are hung: killed below, reported as such
            time.sleep(0.005)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        for p in procs:
            p.wait(timeout=10)
    outcomes = []
    for k, out in enumerate(outs):
        t_sig, sent_signum = sent[k]
        exit_s = ended[k] - t_sig if k in ended else None
        clean, note = closed_cleanly(out, PACKETS_EACH) if k in ended else (False, "hung: killed")
        outcomes.append(
            StopOutcome(
                out,
                signal.Signals(sent_signum).name,
                t_sig - silent_from,
                exit_s,
                procs[k].returncode if k in ended else None,
                clean,
                note,
            )
        )
    return outcomes


def load_packets(capture: Path = CAPTURE) -> list[bytes]:
    """VLP-16 data packets of a real capture."""
    from recorder.sources.loopback import load_capture

    data, _ = load_capture(capture)
    return data


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.stop_under_load", description=__doc__)
    ap.add_argument("--recorders", type=int, default=40, help="recorders per run (default 40)")
    ap.add_argument("--batch", type=int, default=10, help="recorders started at once (default 10)")
    ap.add_argument("--seed", type=int, default=1, help="random moments and signals (default 1)")
    ap.add_argument("--forced", action="store_true", help="every stop the forced way (SIGSTOP ... SIGCONT)")
    ap.add_argument("--capture", type=Path, default=CAPTURE, help="pcap with VLP-16 data packets")
    a = ap.parse_args(argv)
    import tempfile

    packets = load_packets(a.capture)
    outcomes: list[StopOutcome] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp, loaded_cores():
        for b in range(0, a.recorders, a.batch):
            work = Path(tmp) / f"batch{b // a.batch}"
            work.mkdir()
            n = min(a.batch, a.recorders - b)
            outcomes += stop_trial(n, packets, work, seed=a.seed + b, forced=a.forced)
    exits = [o.exit_s for o in outcomes if o.exit_s is not None]
    within = sum(1 for o in outcomes if o.exit_s is not None and o.exit_s <= EXIT_LIMIT_S)
    clean = sum(o.clean for o in outcomes)
    print(f"{len(outcomes)} recorders, {os.cpu_count()} cores loaded, forced={a.forced}:")
    print(f"  exited within {EXIT_LIMIT_S:g} s: {within}/{len(outcomes)}")
    print(f"  closed cleanly (summary, close record, all {PACKETS_EACH} packets): {clean}/{len(outcomes)}")
    if exits:
        print(
            f"  exit after the signal: median {sorted(exits)[len(exits) // 2]:.2f} s, max {max(exits):.2f} s"
        )
    for o in outcomes:
        if not o.ok:
            print(f"  NOT OK: {o.out.name} {o.signal} after {o.silent_s:.2f} s silent: {o}")
    print(f"({time.perf_counter() - t0:.1f} s)")
    return 0 if all(o.ok for o in outcomes) else 1


if __name__ == "__main__":
    raise SystemExit(main())
