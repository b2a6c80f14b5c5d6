"""The resident memory of this process now (Linux ``/proc``), for the replay's memory reports."""

from __future__ import annotations

import os


def rss_mb() -> float | None:
    """Resident set size in MB, or None where ``/proc/self/statm`` does not exist."""
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            resident_pages = int(f.read().split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return resident_pages * os.sysconf("SC_PAGE_SIZE") / 1e6
