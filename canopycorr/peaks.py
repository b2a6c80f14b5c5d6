"""Peaks of a 1-D signal, kept at least a distance apart: ``scipy.signal.find_peaks(x, distance=d)``.

The same indices as scipy's function with only ``distance`` given, in numpy alone: importing
``scipy.signal`` costs more than a second (it pulls in ``scipy.stats``), paid by every process
that finds trees. A peak is a run of one or more equal samples with a smaller sample on each side
(never the first or the last sample); a flat peak is reported at the middle of its run, rounded
down. Peaks closer than ``ceil(distance)`` samples to a higher one are dropped, the highest first;
equal heights are ranked as ``np.argsort`` ranks them, as scipy does.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from canopycorr.errors import ConfigError

IntArray = NDArray[np.intp]


def local_maxima(x: ArrayLike) -> IntArray:
    """Indices of the local maxima of ``x`` (flat ones at their middle sample), ascending."""
    v = np.asarray(x, dtype=np.float64)
    if v.ndim != 1:
        raise ConfigError(f"peaks need a 1-D signal, got shape {v.shape}")
    if v.size < 3:
        return np.zeros(0, dtype=np.intp)
    starts = np.concatenate([[0], np.flatnonzero(v[1:] != v[:-1]) + 1])  # runs of equal samples
    ends = np.append(starts[1:], v.size) - 1
    level = v[starts]
    inner = np.arange(1, starts.size - 1)
    is_peak = (level[inner - 1] < level[inner]) & (level[inner + 1] < level[inner])
    k = inner[is_peak]
    return ((starts[k] + ends[k]) // 2).astype(np.intp)


def find_peaks(x: ArrayLike, *, distance: float = 1.0) -> IntArray:
    """Indices of the peaks of ``x`` at least ``distance`` samples apart (``distance`` >= 1)."""
    if not distance >= 1:
        raise ConfigError(f"peak distance must be at least 1 sample, got {distance!r}")
    v = np.asarray(x, dtype=np.float64)
    peaks = local_maxima(v)
    d = math.ceil(distance)
    if peaks.size < 2 or d <= 1:
        return peaks
    # Neighbours closer than d to each peak: a contiguous range, since the peaks ascend.
    first = np.searchsorted(peaks, peaks - d, side="right")
    stop = np.searchsorted(peaks, peaks + d, side="left")
    keep = np.ones(peaks.size, dtype=bool)
    for j in np.argsort(v[peaks])[::-1].tolist():  # highest first
        if keep[j]:
            keep[first[j] : j] = False
            keep[j + 1 : stop[j]] = False
    return peaks[keep]
