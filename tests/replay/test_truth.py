"""TruthPoses: interpolation over only the keyframes a query needs is scipy's Slerp over the whole
track, to the bit; positions, distances and coverage errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from replay.truth import TruthCoverageError, TruthPoses


def _track(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = 1.7e9 + np.cumsum(rng.uniform(0.004, 0.006, n))
    return t, Rotation.random(n, random_state=seed).as_matrix(), rng.normal(size=(n, 3))


@settings(max_examples=25, deadline=None)
@given(n=st.integers(2, 400), seed=st.integers(0, 2**16), k=st.integers(1, 60))
def test_rotations_equal_a_slerp_over_the_whole_track(n: int, seed: int, k: int) -> None:
    t, rot, pos = _track(n, seed)
    rng = np.random.default_rng(seed + 1)
    # Random times, the keyframe times themselves and both ends.
    q = np.concatenate([rng.uniform(t[0], t[-1], k), t[rng.integers(0, n, 5)], t[[0, -1]]])
    got_rot, got_pos = TruthPoses(t, rot, pos).poses(q)
    np.testing.assert_array_equal(got_rot, Slerp(t, Rotation.from_matrix(rot))(q).as_matrix())
    want_pos = np.stack([np.interp(q, t, pos[:, j]) for j in range(3)], -1)
    np.testing.assert_array_equal(got_pos, want_pos)


def test_time_after_follows_the_track_and_refuses_beyond_it() -> None:
    t = np.arange(0.0, 10.0, 0.5)
    pos = np.c_[2.0 * t, np.zeros_like(t), np.zeros_like(t)]  # 2 m/s along x
    poses = TruthPoses(t, np.stack([np.eye(3)] * t.size), pos)
    assert poses.time_after(1.0, 3.0) == pytest.approx(2.5, abs=1e-12)
    with pytest.raises(TruthCoverageError, match="truth track ends"):
        poses.time_after(9.0, 5.0)
    with pytest.raises(TruthCoverageError, match="outside /truth/pose"):
        poses.poses(np.array([10.5]))
