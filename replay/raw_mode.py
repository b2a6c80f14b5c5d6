"""How many of each scan's raw points go into the Rerun recording: ``thin`` (default), ``full``, ``none``.

Light on purpose (no rerun, no numpy): the CLI reads the choices when it builds its parser.

- ``full``: every decoded point of every scan (about 120 MB of ``.rrd`` a minute of drive).
- ``thin``: every scan, every ``RAW_STRIDE``-th point of it, in the decoder's order (firing by
  firing, the 16 lasers in turn), so all 16 rings stay, each at a fifth of its azimuth steps;
  a scan of ``n`` points keeps ``ceil(n / RAW_STRIDE)``. A stride prime to 16 walks through the
  lasers rather than keeping some rings and dropping others.
- ``none``: no raw scans; trees, maps, outlines and the drive are logged as ever.

The mode and its rule are stored in the recording (property ``raw_scans``).
"""

from __future__ import annotations

RAW_MODES = ("thin", "full", "none")
DEFAULT_RAW = "thin"
#: ``thin`` keeps points 0, 5, 10, ... of every scan.
RAW_STRIDE = 5


def raw_stride(mode: str) -> int:
    """The step between kept points of a scan: 1 for ``full``, 0 for ``none`` (keep nothing)."""
    if mode not in RAW_MODES:
        raise ValueError(f"raw mode must be one of {', '.join(RAW_MODES)}, got {mode!r}")
    return {"full": 1, "thin": RAW_STRIDE, "none": 0}[mode]


def kept_points(n_points: int, mode: str) -> int:
    """How many of a scan's ``n_points`` the mode logs."""
    stride = raw_stride(mode)
    return 0 if stride == 0 else -(-n_points // stride)


def raw_rule(mode: str) -> str:
    """One line on what the mode keeps, as stored in the recording and shown in ``--help``."""
    stride = raw_stride(mode)
    if stride == 0:
        return "no raw scans"
    if stride == 1:
        return "every point of every scan"
    return f"every scan, every {stride}th point of it (ceil(n / {stride}) of n)"
