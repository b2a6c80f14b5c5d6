"""The resident memory of this process (Linux ``/proc``), for the replay's memory reports, and
handing freed heap memory back to the system so that it stays flat over a long drive."""

from __future__ import annotations

import ctypes
import os
import resource
import sys
from collections.abc import Callable
from typing import cast


def rss_mb() -> float | None:
    """Resident set size in MB, or None where ``/proc/self/statm`` does not exist."""
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            resident_pages = int(f.read().split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return resident_pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def peak_rss_mb() -> float:
    """This process's peak resident set size in MB: ``VmHWM`` from ``/proc``, else ``getrusage``.

    ``/proc`` first because Linux carries ``ru_maxrss`` over ``fork`` and ``exec``: a process
    started from a large parent reports the parent's peak as its own.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024 / 1e6
    except (OSError, ValueError, IndexError):
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux, bytes on macOS
    return peak / 1e6 if sys.platform == "darwin" else peak * 1024 / 1e6


def _glibc_malloc_trim() -> Callable[[int], int] | None:
    """glibc's ``malloc_trim``, or None on another C library or platform."""
    try:
        libc = ctypes.CDLL(None)
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return cast("Callable[[int], int]", trim)


_MALLOC_TRIM = _glibc_malloc_trim()


def release_free_memory() -> bool:
    """Hand the C heap's free pages back to the system (glibc ``malloc_trim``); whether it could.

    A replay allocates and frees many buffers of many sizes per rotation (decoded points, Arrow
    arrays for Rerun); glibc keeps freed memory in its arenas, so resident memory creeps up with
    the drive's length although the live data does not (measured on a 20-minute drive: +23 MB
    without trimming; with a trim every 64 rotations, +0.6 MB over its second half). Takes
    0.2 ms to a few ms.
    """
    if _MALLOC_TRIM is None:
        return False
    _MALLOC_TRIM(0)
    return True
