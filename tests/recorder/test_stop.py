"""The live recorder stops when told: at once while the sensor is silent, with the cores loaded,
after the forced stop of the issue (a signal landing past a timed wait's deadline), and before its
file exists. Every file it leaves is closed cleanly.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from benchmarks.stop_under_load import EXIT_LIMIT_S, closed_cleanly, stop_trial
from recorder import logformat as lf
from recorder.reading import open_drive
from recorder.sources.endpoints import parse_endpoint
from recorder.sources.loopback import load_capture
from recorder.sources.session import RecordConfig, RecordingSession

REPO_ROOT = Path(__file__).resolve().parents[2]
linux_only = pytest.mark.skipif(sys.platform != "linux", reason="SIGSTOP/tgkill reproduction: Linux")


def _report(outcomes: list) -> str:
    return "\n".join(f"{o.out.name} {o.signal} exit {o.exit_s} rc {o.returncode} {o.note}" for o in outcomes)


@pytest.mark.slow
def test_silent_recorders_stop_at_once_with_the_cores_loaded(tmp_path, busy_cores, rust_example_pcap):
    data, _ = load_capture(rust_example_pcap)
    outcomes = stop_trial(10, data, tmp_path, seed=7)
    assert {o.signal for o in outcomes} == {"SIGTERM", "SIGINT"}  # both kinds met
    assert all(o.ok for o in outcomes), _report(outcomes)
    assert max(o.exit_s or 99.0 for o in outcomes) <= EXIT_LIMIT_S


@linux_only
@pytest.mark.slow
def test_the_forced_stop_no_longer_hangs(tmp_path, rust_example_pcap):
    """SIGSTOP, SIGTERM to the main thread, 0.3 s, SIGCONT: hung 5 of 5 before the wake-up item."""
    data, _ = load_capture(rust_example_pcap)
    outcomes = stop_trial(4, data, tmp_path, seed=3, forced=True)
    assert all(o.ok for o in outcomes), _report(outcomes)


def test_stop_wakes_a_session_blocked_on_a_silent_source(tmp_path):
    """In process: the writer loop ends right after stop() even with no packet ever arriving."""
    cfg = RecordConfig(tmp_path / "idle.mcap", lidar=parse_endpoint("udp://127.0.0.1:0"))
    session = RecordingSession(cfg)
    runner = threading.Thread(target=session.run)
    runner.start()
    try:
        time.sleep(0.3)
        t0 = time.monotonic()
        session.stop()
        runner.join(timeout=5)
        assert not runner.is_alive()
        assert time.monotonic() - t0 < 1.0
    finally:
        session.stop()
        runner.join(timeout=5)
    assert closed_cleanly(cfg.out, 0) == (True, "")


def _wait_for_handler(pid: int, signum: int, timeout_s: float = 30.0) -> None:
    """Wait (bounded) until process ``pid`` catches ``signum`` (its SigCgt mask in /proc)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with open(f"/proc/{pid}/status") as f:
            caught = next(int(line.split()[1], 16) for line in f if line.startswith("SigCgt:"))
        if caught & (1 << (signum - 1)):
            return
        time.sleep(0.005)
    raise AssertionError(f"process {pid} installed no handler for signal {signum} in {timeout_s} s")


def test_a_stop_before_the_file_exists_still_closes_it(tmp_path, reaped):
    """SIGTERM as soon as the handler is in (the recorder is still importing): remembered, then
    the session starts, stops at once and closes the file: exit 0, no traceback."""
    out = tmp_path / "early.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    cmd = [sys.executable, "-m", "recorder.cli", "record", "--out", str(out), "--lidar", "udp://127.0.0.1:0"]
    proc = reaped(
        subprocess.Popen(
            [*cmd, "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
        )
    )
    # As early as the recorder can take a signal at all: once its handler is in (the interpreter
    # itself needs a moment to start, longer on a loaded host), before the heavy imports and the file.
    _wait_for_handler(proc.pid, signal.SIGTERM)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    assert "Traceback" not in stderr and f"wrote {out}" in stdout
    with open_drive(out) as d:
        assert d.has_summary and lf.METADATA_CLOSE in d.metadata()
