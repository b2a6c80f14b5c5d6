"""Streaming keeps its schedule: deadline pacing, a lag warning, a stop that wakes it at once."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from recorder.sim.drive import SensorEvent
from recorder.sim.stream import START_LINE, stream_events

REPO_ROOT = Path(__file__).resolve().parents[3]


class _Sink:
    """A target that records when each payload went out; ``stall_s`` once at ``stall_at``."""

    name = "sink"

    def __init__(self, stall_at: int = -1, stall_s: float = 0.0) -> None:
        self.sent: list[float] = []
        self.stall_at, self.stall_s = stall_at, stall_s

    def send(self, payload: bytes) -> bool:
        if len(self.sent) == self.stall_at:
            time.sleep(self.stall_s)
        self.sent.append(time.monotonic())
        return True

    def close(self) -> None:
        pass


def _events(n: int, spacing_ns: int) -> list[SensorEvent]:
    return [SensorEvent("lidar", k * spacing_ns, k * spacing_ns, b"x") for k in range(n)]


def test_a_stall_is_caught_up_and_warned_about_once() -> None:
    sink = _Sink(stall_at=10, stall_s=0.25)
    warnings: list[str] = []
    events = _events(400, 1_000_000)  # 0.4 s of drive, a packet a millisecond
    report = stream_events(events, {"lidar": sink}, rate=1.0, warn=warnings.append)  # type: ignore[dict-item]
    assert report.sent == {"lidar": 400} and not report.stopped
    assert report.max_lag_s >= 0.2
    assert len(warnings) == 1 and "behind real time" in warnings[0]
    # everything due during the stall went out at once, then the schedule held: no drift
    assert report.wall_s < 0.4 + 0.2
    assert sink.sent[-1] - sink.sent[0] < 0.6


def test_a_stop_wakes_the_wait_at_once() -> None:
    sink = _Sink()
    stop = threading.Event()
    events = [*_events(2, 1_000_000), SensorEvent("lidar", 60_000_000_000, 0, b"late")]  # then a minute idle
    result: list[object] = []
    runner = threading.Thread(
        target=lambda: result.append(stream_events(events, {"lidar": sink}, stop=stop))  # type: ignore[dict-item]
    )
    t0 = time.monotonic()
    runner.start()
    time.sleep(0.2)
    stop.set()
    runner.join(timeout=10)
    assert not runner.is_alive() and time.monotonic() - t0 < 5
    report = result[0]
    assert report.stopped and report.sent == {"lidar": 2}  # type: ignore[attr-defined]


def test_simulate_announces_the_start_and_ends_at_once_on_sigterm() -> None:
    cmd = [sys.executable, "-m", "replay", "simulate", "--site", "flat", "--duration", "5", "--seed", "1"]
    cmd += [
        "--stream-lidar",
        "udp://127.0.0.1:9",
        "--rate",
        "0.01",
    ]  # discard port, 100x slower than real time
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stderr is not None
        lines = []
        for line in proc.stderr:  # ends at the start line, or at EOF if the process dies
            lines.append(line)
            if START_LINE in line:
                break
        assert lines and lines[-1].startswith(f"canopycorr simulate: {START_LINE}"), "".join(lines)
        time.sleep(0.5)  # the first packets go out, then the wait for the next
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
        assert time.monotonic() - t0 < 10
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0 and "canopycorr simulate: interrupted" in err
    assert "sent {'lidar':" in out


def test_simulate_errors_carry_the_command_prefix() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "replay", "simulate", "--duration", "-1", "--out", "x.mcap"],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
    )
    assert proc.returncode == 2 and proc.stderr.startswith("canopycorr simulate: "), proc.stderr
