"""Resident memory: read from /proc, and freed heap memory handed back to the system."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from replay.memory import peak_rss_mb, release_free_memory, rss_mb

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="/proc and glibc's malloc_trim")


def test_rss_follows_an_allocation() -> None:
    before = rss_mb()
    block = np.ones(40_000_000 // 8)  # 40 MB, touched
    during = rss_mb()
    assert before is not None and during is not None
    assert during - before > 35
    del block


def test_freed_heap_memory_goes_back_to_the_system() -> None:
    # 2,000 blocks of 96 kB (below glibc's mmap threshold: on the heap), all freed but the last,
    # which pins the top of the heap so that glibc cannot give the rest back by itself.
    blocks = [np.ones(12_000) for _ in range(2000)]
    top = blocks[-1]
    del blocks
    held = rss_mb()
    assert release_free_memory()
    after = rss_mb()
    assert held is not None and after is not None
    assert held - after > 150  # of the 192 MB freed
    assert top.sum() == 12_000


def test_the_peak_is_the_process_own_not_its_parents() -> None:
    # A child started while this process holds 300 MB: its own peak is far below that (Linux's
    # ru_maxrss would report this process's high-water mark, carried over fork and exec).
    import subprocess

    held = np.ones(300_000_000 // 8)
    code = "from replay.memory import peak_rss_mb; print(peak_rss_mb())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    child_peak = float(out.stdout)
    own_peak = peak_rss_mb()
    assert own_peak is not None and own_peak > 300
    assert 5 < child_peak < 150
    assert held[-1] == 1.0
