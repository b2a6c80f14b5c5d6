"""Input checks shared by the method's steps: each failure names the array and the problem."""

from __future__ import annotations

from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from canopycorr.errors import CanopycorrError, ConfigError, EmptyCloudError, InvalidPointsError

FloatArray = NDArray[np.float64]
ArrayT = TypeVar("ArrayT", bound=np.ndarray)


def as_coords(
    points: ArrayLike,
    name: str,
    ncols: int,
    *,
    min_rows: int = 0,
    error: type[CanopycorrError] = InvalidPointsError,
    unit: str = "row",
) -> FloatArray:
    """Return ``points`` as a float64 (N, ncols) array of finite values with N >= ``min_rows``.

    Raises ``error`` (default :class:`InvalidPointsError`) for a wrong shape, a non-numeric array
    or NaN/inf (naming the first bad ``unit``, e.g. row or sample), and :class:`EmptyCloudError`
    for too few rows.
    """
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{name}: not a numeric array ({exc})") from None
    if p.ndim != 2 or p.shape[1] != ncols:
        raise error(f"{name}: expected shape (N, {ncols}), got {p.shape}")
    if not np.isfinite(p).all():  # one flat reduction; the per-row one only to name the row
        bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
        i = int(bad[0])
        raise error(f"{name}: {bad.size} {unit}(s) hold NaN or inf, first at {unit} {i}: {p[i].tolist()}")
    if p.shape[0] < min_rows:
        raise EmptyCloudError(f"{name}: needs at least {min_rows} point(s), got {p.shape[0]}")
    return p


def as_vector(
    values: ArrayLike,
    name: str,
    *,
    min_rows: int = 0,
    error: type[CanopycorrError] = InvalidPointsError,
    unit: str = "entry",
) -> FloatArray:
    """Return ``values`` as a float64 1-D array of finite values with at least ``min_rows`` entries.

    Raises ``error`` for a non-numeric array, a wrong number of dimensions or NaN/inf (naming the
    first bad ``unit``), and :class:`EmptyCloudError` for too few entries.
    """
    try:
        v = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{name}: not a numeric array ({exc})") from None
    if v.ndim != 1:
        raise error(f"{name}: expected a 1-D array, got shape {v.shape}")
    bad = ~np.isfinite(v)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise error(f"{name}: {int(bad.sum())} value(s) are NaN or inf, first at {unit} {i}")
    if v.shape[0] < min_rows:
        raise EmptyCloudError(f"{name}: needs at least {min_rows} value(s), got {v.shape[0]}")
    return v


def positive(value: float, name: str) -> float:
    """A finite, strictly positive parameter, or :class:`ConfigError`."""
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def readonly(array: ArrayT) -> ArrayT:
    """Mark an array the caller owns as read-only (records handed between stages stay frozen)."""
    array.setflags(write=False)
    return array
