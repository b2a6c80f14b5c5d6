"""How much of the raw scans goes into the Rerun recording: ``thin`` (default), ``full``, ``none``.

Light on purpose (no rerun, no numpy): the CLI reads the choices when it builds its parser.

- ``full``: every decoded point of every scan (about 125 MB of ``.rrd`` a minute of drive, on
  top of about 19 MB a minute for the trees, maps, outlines and the drive).
- ``thin``: every ``SCAN_STEP``-th scan (the 1st, 3rd, 5th, ... the replay reads), and of each
  every ``POINT_STEP``-th point in the decoder's order (firing by firing, the 16 lasers in turn),
  so every ring stays, at a fifth of its azimuth steps: a kept scan of ``n`` points keeps
  ``ceil(n / POINT_STEP)``. A point step prime to 16 walks through the lasers rather than
  keeping some rings and dropping others. About a tenth of the raw points: an hour of drive
  within 2 GB.
- ``none``: no raw scans; trees, maps, outlines and the drive are logged as ever.

The mode and its rule are stored in the recording (property ``raw_scans``).
"""

from __future__ import annotations

RAW_MODES = ("thin", "full", "none")
DEFAULT_RAW = "thin"
#: ``thin`` keeps scans 0, 2, 4, ... and of each the points 0, 5, 10, ...
SCAN_STEP = 2
POINT_STEP = 5
_STEPS = {"full": (1, 1), "thin": (SCAN_STEP, POINT_STEP), "none": (0, 0)}


def raw_steps(mode: str) -> tuple[int, int]:
    """(scan step, point step) of a mode; (0, 0) for ``none`` (keep nothing)."""
    if mode not in _STEPS:
        raise ValueError(f"raw mode must be one of {', '.join(RAW_MODES)}, got {mode!r}")
    return _STEPS[mode]


def kept_points(scan_number: int, n_points: int, mode: str) -> int:
    """How many of the ``scan_number``-th scan's (0-based, as read) ``n_points`` the mode logs."""
    scan_step, point_step = raw_steps(mode)
    if scan_step == 0 or scan_number % scan_step:
        return 0
    return -(-n_points // point_step)


def raw_rule(mode: str) -> str:
    """One line on what the mode keeps, as stored in the recording and shown in ``--help``."""
    scan_step, point_step = raw_steps(mode)
    if scan_step == 0:
        return "no raw scans"
    if (scan_step, point_step) == (1, 1):
        return "every point of every scan"
    return f"every {scan_step}nd scan, every {point_step}th point of it (ceil(n / {point_step}) of n)"
