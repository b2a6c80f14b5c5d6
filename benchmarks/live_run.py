"""A simulated drive streamed into ``canopycorr record`` over loopback, both as processes, with
busy loops holding the cores from the first packet on: shared by the live benchmarks
(``live_twin``, ``live_correct``)."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from recorder.sim.stream import follow_stderr, follow_stdout

BUSY_LOOP = "while True: pass"
KINDS = ("lidar", "position", "ins")


def cli(*args: str) -> list[str]:
    """A ``canopycorr`` command line run with this interpreter."""
    return [sys.executable, "-m", "replay", *args]


@dataclass(frozen=True)
class LiveRun:
    """What the simulator and the recorder printed."""

    sim_out: str
    sim_err: tuple[str, ...]
    rec_out: str


def stream_into_recorder(
    ports: dict[str, int],
    record_args: Sequence[str],
    sim_args: Sequence[str],
    *,
    duration_s: float,
    busy: int,
    meanwhile: Callable[[], None] | None = None,
) -> LiveRun:
    """Start ``record`` listening on ``ports`` (lidar, position, ins), then ``simulate`` streaming
    to them; ``meanwhile`` runs while the simulator precomputes its drive; ``busy`` loops spin from
    the first packet until the simulator is done; the recorder is stopped as by Ctrl-C."""
    sources = [f"--{k}=udp://127.0.0.1:{ports[k]}" for k in KINDS]
    rec = subprocess.Popen(
        cli("record", *record_args, *sources), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )  # the recorder listens first, as in the field
    streams = [f"--stream-{k}=udp://127.0.0.1:{ports[k]}" for k in KINDS]
    sim = subprocess.Popen(
        cli("simulate", *sim_args, *streams), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    lines: list[str] = []
    started = threading.Event()
    reader = threading.Thread(target=follow_stderr, args=(sim, lines, started), daemon=True)
    reader.start()
    out: list[str] = []
    out_reader = threading.Thread(target=follow_stdout, args=(sim, out), daemon=True)
    out_reader.start()
    loops: list[subprocess.Popen[bytes]] = []
    sim_out = rec_out = ""
    try:
        if meanwhile is not None:
            meanwhile()
        started.wait(timeout=600)
        loops = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(busy)]
        sim.wait(timeout=duration_s + 120)
        reader.join(timeout=10)
        out_reader.join(timeout=10)
        sim_out = "".join(out)
        time.sleep(1.0)
    finally:
        for b in loops:
            b.kill()
            b.wait()
        if sim.poll() is None:
            sim.kill()
            sim.wait()
        rec.send_signal(signal.SIGINT)  # a clean close, as Ctrl-C
        try:
            rec_out = rec.communicate(timeout=120)[0]
        except subprocess.TimeoutExpired:
            rec.kill()
            rec_out = rec.communicate()[0]
    return LiveRun(sim_out, tuple(lines), rec_out)
