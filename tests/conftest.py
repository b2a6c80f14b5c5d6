"""Fixtures for every test that starts a process: whatever fails, nothing is left running."""

from __future__ import annotations

import contextlib
import subprocess
from collections.abc import Callable, Iterator

import psutil
import pytest

from benchmarks.stop_under_load import loaded_cores


def kill_tree(pid: int) -> None:
    """Kill ``pid`` and every descendant it has (workers, a fork server), and reap them."""
    try:
        root = psutil.Process(pid)
    except psutil.NoSuchProcess:
        return
    try:
        procs = [*root.children(recursive=True), root]
    except psutil.NoSuchProcess:
        procs = [root]
    for p in procs:
        with contextlib.suppress(psutil.NoSuchProcess):
            p.kill()
    psutil.wait_procs(procs, timeout=10)


@pytest.fixture
def reaped() -> Iterator[Callable[[subprocess.Popen[str]], subprocess.Popen[str]]]:
    """``reaped(Popen(...))``: the process and all its descendants are killed at teardown."""
    procs: list[subprocess.Popen[str]] = []

    def add(proc: subprocess.Popen[str]) -> subprocess.Popen[str]:
        procs.append(proc)
        return proc

    yield add
    for proc in procs:
        kill_tree(proc.pid)
        if proc.poll() is None:
            proc.wait(timeout=10)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


@pytest.fixture
def busy_cores() -> Iterator[None]:
    """Every core loaded by a busy loop for the test; the loops are always killed after it."""
    with loaded_cores():
        yield
