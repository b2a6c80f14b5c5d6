"""Peak finding without scipy.signal: the very indices of ``scipy.signal.find_peaks(x, distance=d)``."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import gaussian_filter1d
from scipy.signal import find_peaks as scipy_find_peaks

from canopycorr.errors import ConfigError
from canopycorr.peaks import find_peaks, local_maxima

# Few distinct levels make plateaus and equal peak heights (the tie-breaking cases) common.
levels = st.lists(st.integers(0, 4).map(float), min_size=0, max_size=80)
floats = st.lists(
    st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False, width=64), min_size=0, max_size=80
)
distances = st.one_of(st.integers(1, 30).map(float), st.floats(1.0, 30.0, allow_nan=False))


@settings(max_examples=300, deadline=None)
@given(x=st.one_of(levels, floats), distance=distances)
def test_same_peaks_as_scipy(x: list[float], distance: float) -> None:
    expected, _ = scipy_find_peaks(np.asarray(x, dtype=np.float64), distance=distance)
    got = find_peaks(x, distance=distance)
    assert got.dtype == np.intp
    np.testing.assert_array_equal(got, expected)


@settings(max_examples=60, deadline=None)
@given(
    counts=st.lists(st.integers(0, 40), min_size=3, max_size=400),
    sigma=st.floats(0.5, 20.0),
    distance=st.integers(1, 80),
)
def test_same_peaks_as_scipy_on_smoothed_counts(counts: list[int], sigma: float, distance: int) -> None:
    """The signal trees.find_trees feeds it: a histogram smoothed by a Gaussian."""
    density = gaussian_filter1d(np.asarray(counts, dtype=np.float64), sigma, mode="constant")
    expected, _ = scipy_find_peaks(density, distance=distance)
    np.testing.assert_array_equal(find_peaks(density, distance=distance), expected)


def test_plateaus_edges_and_distance_exactly() -> None:
    x = [3.0, 1.0, 2.0, 2.0, 2.0, 2.0, 0.0, 5.0, 0.0, 4.0, 4.0]
    # index 0 and the plateau at the end are never peaks; the flat peak 2..5 is reported at 3
    np.testing.assert_array_equal(local_maxima(x), [3, 7])
    np.testing.assert_array_equal(find_peaks(x, distance=4), [3, 7])
    np.testing.assert_array_equal(find_peaks(x, distance=5), [7])  # 3 is 4 samples from the higher 7
    np.testing.assert_array_equal(find_peaks(x, distance=4.5), [7])  # ceil(4.5) = 5
    assert find_peaks([1.0, 2.0]).size == 0


def test_bad_arguments_name_the_problem() -> None:
    with pytest.raises(ConfigError, match="at least 1 sample"):
        find_peaks([0.0, 1.0, 0.0], distance=0.5)
    with pytest.raises(ConfigError, match="1-D signal"):
        find_peaks(np.zeros((3, 3)))
