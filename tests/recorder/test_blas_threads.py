"""recorder.blas_threads: one OpenBLAS thread per process, asked for before numpy loads."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from recorder.blas_threads import BLAS_THREADS_VARIABLE, one_blas_thread


def test_one_thread_is_asked_for_when_the_user_chose_nothing() -> None:
    env: dict[str, str] = {}
    one_blas_thread(env)
    assert env == {BLAS_THREADS_VARIABLE: "1"}


def test_a_count_the_user_set_is_kept() -> None:
    env = {BLAS_THREADS_VARIABLE: "4"}
    one_blas_thread(env)
    assert env == {BLAS_THREADS_VARIABLE: "4"}


# Threads of a fresh interpreter once numpy's and scipy's OpenBLAS have loaded (Linux's /proc).
_COUNT_THREADS = "import numpy, scipy.linalg; print(len(os.listdir('/proc/self/task')))"


def _threads(prelude: str) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k != BLAS_THREADS_VARIABLE}
    code = f"import os\n{prelude}\n{_COUNT_THREADS}"
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, check=True
    )
    return done.stdout.split()


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="counts threads through Linux's /proc")
def test_a_command_runs_with_no_blas_threads_beside_its_own() -> None:
    # Any command goes through run_command: here one that fails at once (exit 2, no such file).
    prelude = (
        "import contextlib, io\n"
        "from replay.cli import main\n"
        "with contextlib.redirect_stderr(io.StringIO()):\n"
        "    print(main(['info', 'no-such-drive.mcap']))\n"
        f"print(os.environ[{BLAS_THREADS_VARIABLE!r}])"
    )
    assert _threads(prelude) == ["2", "1", "1"]


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="OpenBLAS starts no extra thread on one core")
@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="counts threads through Linux's /proc")
def test_without_it_openblas_starts_threads_of_its_own() -> None:
    # The control: what the command line saves its processes from.
    (count,) = _threads("")
    assert int(count) > 1
