"""The process's stop-signal handler (recorder.stopping): remembered, raised once, held back while
closing, and a second signal says what is being closed and ends the process within a bound."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from recorder.stopping import Interrupted, StopSignals

REPO_ROOT = Path(__file__).resolve().parents[2]


def test_a_signal_is_remembered_then_raised_once() -> None:
    stops = StopSignals()
    stops._handle(signal.SIGTERM, None)  # before the command chose: only remembered
    assert stops.requested
    with pytest.raises(Interrupted) as raised:
        stops.raise_on_stop()
    assert raised.value.exit_code == 143
    stops.raise_on_stop()  # raised once only


def test_a_signal_while_closing_is_raised_when_the_block_ends() -> None:
    stops = StopSignals()
    stops.raise_on_stop()
    with pytest.raises(Interrupted) as raised, stops.shielded("the workers"):
        stops._handle(signal.SIGINT, None)  # held back: the cleanup goes on
        finished = True
    assert finished and raised.value.exit_code == 130


def test_callbacks_run_at_once_even_for_an_earlier_signal() -> None:
    stops = StopSignals()
    stops._handle(signal.SIGINT, None)
    calls: list[int] = []
    stops.on_stop(lambda: calls.append(1))
    assert calls == [1]


_CLOSING_FOREVER = textwrap.dedent(
    """
    import sys, time
    import recorder.stopping as stopping
    stopping.ABANDON_AFTER_S = 1.0
    stopping.STOP.install()
    stopping.STOP.raise_on_stop()
    try:
        with stopping.STOP.shielded("out.rrd"):
            print("closing", flush=True)
            time.sleep(60)  # a close that never ends
    except KeyboardInterrupt:
        pass
    """
)


def test_a_second_signal_says_what_is_closing_and_ends_within_the_bound(reaped) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    cmd = [sys.executable, "-c", _CLOSING_FOREVER]
    proc = reaped(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env))
    assert proc.stdout.readline().strip() == "closing"
    proc.send_signal(signal.SIGINT)
    time.sleep(0.2)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert time.monotonic() - t0 < 5.0
    assert proc.returncode == 130
    assert err.strip() == "canopycorr: still stopping: closing out.rrd; ends within 1 s"
