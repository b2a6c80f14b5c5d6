"""Tests of the INS timeline: validation, slerp, track distance, time after d, bulk poses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from canopycorr.errors import (
    ConfigError,
    InsGapError,
    InsTimelineError,
    NonMonotonicTimeError,
    OutOfCoverageError,
)
from canopycorr.frames import attitude_to_matrix, matrix_to_attitude
from canopycorr.geodesy import LocalTangentPlane
from canopycorr.timeline import (
    STUDY_DISTANCES_M,
    STUDY_SPEED_MPS,
    VLP16_FIRING_SEQUENCE_S,
    AttitudeChange,
    InsTimeline,
)

T0 = 1.7e9  # a realistic UTC epoch: float64 still resolves 0.24 us here
HEADING = 136.0
ORCHARD = LocalTangentPlane(39.9390, -77.2568, 180.0)


def straight_drive(
    duration_s: float = 10.0, rate_hz: float = 50.0, speed: float = STUDY_SPEED_MPS
) -> InsTimeline:
    """A level straight drive at constant speed on heading 136 deg, with gentle roll/pitch motion."""
    t = T0 + np.arange(int(duration_s * rate_hz) + 1) / rate_hz
    s = speed * (t - T0)
    h = math.radians(HEADING)
    pos = np.column_stack([s * math.sin(h), s * math.cos(h), np.zeros_like(s)])  # east, north
    roll = 2.0 * np.sin(0.5 * (t - T0))
    pitch = 3.0 * np.sin(0.3 * (t - T0))
    return InsTimeline(t, roll, pitch, np.full_like(t, HEADING), pos)


# ---------------------------------------------------------------- construction


def test_from_geodetic_matches_enu_track_to_the_millimetre() -> None:
    tl = straight_drive()
    lat, lon, alt = ORCHARD.to_lla(tl.position_enu)
    geo = InsTimeline.from_geodetic(
        tl.t_s, tl.roll_deg, tl.pitch_deg, tl.yaw_deg, lat, lon, alt, origin=ORCHARD
    )
    np.testing.assert_allclose(geo.position_enu, tl.position_enu, atol=1e-6)
    np.testing.assert_allclose(geo.distance_m, tl.distance_m, atol=1e-6)
    # default origin is the first fix
    first = InsTimeline.from_geodetic(tl.t_s, tl.roll_deg, tl.pitch_deg, tl.yaw_deg, lat, lon, alt)
    assert first.origin is not None
    np.testing.assert_allclose(first.position_enu[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(first.distance_m[-1], tl.distance_m[-1], atol=1e-6)


def test_distance_is_3d_arc_length() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    pos = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [3.0, 4.0, 12.0], [3.0, 4.0, 12.0]])
    tl = InsTimeline(t, np.zeros(4), np.zeros(4), np.zeros(4), pos, max_gap_s=2.0)
    np.testing.assert_array_equal(tl.distance_m, [0.0, 5.0, 17.0, 17.0])
    assert tl.distance_at(1.5) == pytest.approx(11.0)


def test_arrays_are_private_and_read_only() -> None:
    t = np.array([0.0, 0.1, 0.2])
    roll = np.zeros(3)
    tl = InsTimeline(t, roll, np.zeros(3), np.zeros(3), np.zeros((3, 3)))
    roll[0] = 50.0  # the caller's array stays theirs
    assert tl.roll_deg[0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        tl.t_s[0] = 1.0
    assert t.flags.writeable
    assert (tl.t_start, tl.t_end, len(tl)) == (0.0, 0.2, 3)


# ---------------------------------------------------------------- attitude


def test_attitude_at_samples_is_exact() -> None:
    tl = straight_drive()
    roll, pitch, yaw = tl.attitude_at(tl.t_s)
    np.testing.assert_allclose(roll, tl.roll_deg, atol=1e-9)
    np.testing.assert_allclose(pitch, tl.pitch_deg, atol=1e-9)
    np.testing.assert_allclose(yaw, tl.yaw_deg, atol=1e-9)
    np.testing.assert_allclose(
        tl.rotation_at(tl.t_s[3]), attitude_to_matrix(tl.roll_deg[3], tl.pitch_deg[3], HEADING), atol=1e-12
    )


def test_slerp_midpoint_of_a_single_axis_turn_is_exact() -> None:
    t = np.array([0.0, 0.1])
    turn = InsTimeline(t, [0.0, 0.0], [0.0, 0.0], [10.0, 20.0], np.zeros((2, 3)))
    assert float(turn.attitude_at(0.05)[2]) == pytest.approx(15.0, abs=1e-9)
    assert float(turn.attitude_at(0.025)[2]) == pytest.approx(12.5, abs=1e-9)
    tilt = InsTimeline(t, [4.0, 8.0], [0.0, 0.0], [136.0, 136.0], np.zeros((2, 3)))
    assert float(tilt.attitude_at(0.05)[0]) == pytest.approx(6.0, abs=1e-9)


def test_slerp_is_not_euler_interpolation() -> None:
    # Roll and yaw changing together: slerp takes the geodesic, which differs from averaging the
    # Euler angles; the midpoint rotation is the exact half of the relative rotation.
    t = np.array([0.0, 0.1])
    tl = InsTimeline(t, [0.0, 20.0], [0.0, 0.0], [0.0, 40.0], np.zeros((2, 3)))
    r0, r1, rm = tl.rotation_at(np.array([0.0, 0.1, 0.05]))
    half = r0.T @ rm
    np.testing.assert_allclose(half @ half, r0.T @ r1, atol=1e-12)


def test_slerp_crosses_north_the_short_way() -> None:
    tl = InsTimeline([0.0, 0.1], [0.0, 0.0], [0.0, 0.0], [358.0, 2.0], np.zeros((2, 3)))
    assert float(tl.attitude_at(0.025)[2]) == pytest.approx(359.0, abs=1e-9)
    assert float(tl.attitude_at(0.075)[2]) == pytest.approx(1.0, abs=1e-9)


def test_attitude_change_yaw_359_to_1_is_plus_2() -> None:
    tl = InsTimeline([0.0, 0.02], [1.0, 1.5], [2.0, 1.0], [359.0, 1.0], np.zeros((2, 3)))
    d_roll, d_pitch, d_yaw = tl.attitude_change(0.0, 0.02)
    assert d_yaw == pytest.approx(2.0, abs=1e-9)
    assert d_roll == pytest.approx(0.5, abs=1e-9)
    assert d_pitch == pytest.approx(-1.0, abs=1e-9)
    assert tl.attitude_change(0.02, 0.0)[2] == pytest.approx(-2.0, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.floats(-60.0, 60.0), min_size=2, max_size=30),
    st.floats(0.0, 1.0),
)
def test_interpolation_stays_within_sample_bounds(rolls: list[float], frac: float) -> None:
    n = len(rolls)
    t = np.arange(n) * 0.02
    pos = np.cumsum(np.random.default_rng(n).normal(size=(n, 3)), axis=0)
    tl = InsTimeline(t, rolls, np.zeros(n), np.full(n, 90.0), pos)
    q = np.minimum(t[:-1] + frac * 0.02, t[1:])  # frac = 1 must not round past the last sample
    roll, _, _ = tl.attitude_at(q)
    lo = np.minimum(tl.roll_deg[:-1], tl.roll_deg[1:])
    hi = np.maximum(tl.roll_deg[:-1], tl.roll_deg[1:])
    assert np.all(roll >= lo - 1e-9) and np.all(roll <= hi + 1e-9)
    # slerp about one axis is linear in the angle
    np.testing.assert_allclose(roll, tl.roll_deg[:-1] + frac * np.diff(tl.roll_deg), atol=1e-8)
    p = tl.position_at(q)
    assert np.all(p >= np.minimum(pos[:-1], pos[1:]) - 1e-9)
    assert np.all(p <= np.maximum(pos[:-1], pos[1:]) + 1e-9)


# ---------------------------------------------------------------- distance and time after d


def test_time_after_constant_speed_is_d_over_v() -> None:
    tl = straight_drive()
    t0 = T0 + 1.0
    got = [tl.time_after(t0, d, method="constant_speed") - t0 for d in STUDY_DISTANCES_M]
    np.testing.assert_allclose(got, [1.952, 3.904, 5.856], atol=1e-6)
    assert tl.time_after(t0, 2.44, method="constant_speed", speed_mps=2.44) - t0 == pytest.approx(
        1.0, abs=1e-6
    )


def test_time_after_track_on_a_constant_speed_drive_matches_d_over_v() -> None:
    tl = straight_drive()
    t0 = T0 + 1.234
    for d in STUDY_DISTANCES_M:
        assert tl.time_after(t0, d) - t0 == pytest.approx(d / STUDY_SPEED_MPS, abs=1e-6)


def test_time_after_track_counts_a_climb_and_a_stop() -> None:
    # 1 m/s along x for 2 s, stopped 2 s, then climbing a 3-4-5 slope (0.8 m/s forward, 0.6 up).
    t = np.arange(0.0, 8.0 + 1e-9, 0.1)
    x = np.where(t < 2, t, np.where(t < 4, 2.0, 2.0 + 0.8 * (t - 4)))
    z = np.where(t < 4, 0.0, 0.6 * (t - 4))
    tl = InsTimeline(
        t, np.zeros_like(t), np.zeros_like(t), np.full_like(t, 90.0), np.column_stack([x, 0 * x, z])
    )
    assert tl.distance_at(3.0) == pytest.approx(2.0)
    # first arrival: the stop does not move the answer past the moment the vehicle got there
    assert float(tl.time_at_distance(2.0)) == pytest.approx(2.0, abs=1e-9)
    # 1 m from t=1.5: 0.5 m before the stop, the stop, then 0.5 m of 3D slope at 1 m/s
    assert tl.time_after(1.5, 1.0) == pytest.approx(4.5, abs=1e-9)
    # the constant-speed variant knows nothing of the stop
    assert tl.time_after(1.5, 1.0, method="constant_speed", speed_mps=1.0) == pytest.approx(2.5)


def test_min_step_ignores_standing_jitter() -> None:
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 10.0, 0.02)
    pos = rng.normal(scale=0.01, size=(len(t), 3))  # RTK-like jitter, vehicle standing
    raw = InsTimeline(t, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t), pos)
    deadband = InsTimeline(t, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t), pos, min_step_m=0.1)
    assert raw.distance_m[-1] > 5.0  # jitter adds metres of spurious track
    assert deadband.distance_m[-1] < 0.3
    assert np.all(np.diff(deadband.distance_m) >= 0)


def test_min_step_keeps_a_real_drive_exact() -> None:
    # 1 m/s along x with irregular sample spacing: between counted samples the odometer grows
    # linearly in time, so it matches the true distance up to the last counted sample and never
    # lags by more than min_step_m.
    rng = np.random.default_rng(11)
    t = np.cumsum(rng.uniform(0.005, 0.04, size=400))
    pos = np.column_stack([t - t[0], np.zeros_like(t), np.zeros_like(t)])
    tl = InsTimeline(
        t, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t), pos, max_gap_s=0.1, min_step_m=0.05
    )
    error = pos[:, 0] - tl.distance_m
    assert np.all(error >= -1e-9) and np.all(error < 0.05)
    counted_span = t <= t[np.flatnonzero(np.diff(tl.distance_m) > 0)[-1] + 1]
    np.testing.assert_allclose(tl.distance_m[counted_span], pos[counted_span, 0], atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.floats(0.001, 0.1), min_size=2, max_size=40),
    st.floats(0.0, 1.0),
)
def test_time_at_distance_inverts_distance_at(steps: list[float], frac: float) -> None:
    n = len(steps) + 1
    t = 100.0 + np.arange(n) * 0.02
    heading = np.cumsum(np.r_[0.0, np.full(n - 1, 0.05)])
    moves = (
        np.column_stack([np.cos(heading[1:]), np.sin(heading[1:]), np.zeros(n - 1)])
        * np.asarray(steps)[:, None]
    )
    pos = np.vstack([np.zeros(3), np.cumsum(moves, axis=0)])
    tl = InsTimeline(t, np.zeros(n), np.zeros(n), np.zeros(n), pos)
    q = tl.t_start + frac * (tl.t_end - tl.t_start)
    assert float(tl.time_at_distance(tl.distance_at(q))) == pytest.approx(q, abs=1e-9)
    s = frac * tl.distance_m[-1]
    assert float(tl.distance_at(tl.time_at_distance(s))) == pytest.approx(s, abs=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.sampled_from([0.0, 0.0, 0.02, 0.05]), min_size=2, max_size=40), st.floats(0.0, 1.0))
def test_distance_at_time_at_distance_with_stops(steps: list[float], frac: float) -> None:
    n = len(steps) + 1
    x = np.r_[0.0, np.cumsum(steps)]
    tl = InsTimeline(
        np.arange(n) * 0.02, np.zeros(n), np.zeros(n), np.zeros(n), np.column_stack([x, 0 * x, 0 * x])
    )
    s = frac * tl.distance_m[-1]
    t = float(tl.time_at_distance(s))
    assert float(tl.distance_at(t)) == pytest.approx(s, abs=1e-12)
    earlier = tl.t_s[tl.t_s < t]  # the first arrival: no earlier sample has reached s
    assert np.all(tl.distance_m[: len(earlier)] < s + 1e-12) or s == 0.0


def test_attitude_changes_per_distance() -> None:
    tl = straight_drive()
    t_ref = T0 + 1.0
    changes = tl.attitude_changes(t_ref)
    assert [c.distance_m for c in changes] == list(STUDY_DISTANCES_M)
    for c in changes:
        assert isinstance(c, AttitudeChange)
        assert c.delay_s == pytest.approx(c.distance_m / STUDY_SPEED_MPS, abs=1e-6)
        assert (c.d_roll_deg, c.d_pitch_deg, c.d_yaw_deg) == pytest.approx(
            tl.attitude_change(t_ref, c.t_spray_s), abs=1e-9
        )
        expected_roll = 2.0 * math.sin(0.5 * (c.t_spray_s - T0)) - 2.0 * math.sin(0.5)
        assert c.d_roll_deg == pytest.approx(expected_roll, abs=1e-3)
    custom = tl.attitude_changes(t_ref, (1.0,), method="constant_speed", speed_mps=2.0)
    assert custom[0].t_spray_s == pytest.approx(t_ref + 0.5)


# ---------------------------------------------------------------- bulk poses


class CountingSlerp:
    def __init__(self, inner) -> None:
        self.inner = inner
        self.evaluated = 0

    def __call__(self, times):
        self.evaluated += np.size(times)
        return self.inner(times)


def test_poses_at_evaluates_slerp_once_per_unique_time() -> None:
    tl = straight_drive()
    counter = CountingSlerp(tl._slerp)
    object.__setattr__(tl, "_slerp", counter)
    firing = T0 + 2.0 + np.arange(5) * 0.01
    t = np.repeat(firing, 2000)  # 10,000 points on 5 distinct times
    r, p = tl.poses_at(t)
    assert counter.evaluated == 5
    assert r.shape == (10_000, 3, 3) and p.shape == (10_000, 3)
    np.testing.assert_allclose(r[::2000], tl.rotation_at(firing), atol=1e-15)
    np.testing.assert_allclose(p[::2000], tl.position_at(firing), atol=1e-12)


def test_poses_at_fixed_step_grid() -> None:
    tl = straight_drive()
    # one 300 RPM rotation of per-point times: 2.304 us between firings, 200 ms in all
    t = T0 + 3.0 + np.arange(0, 0.2, 2.304e-6)
    counter = CountingSlerp(tl._slerp)
    object.__setattr__(tl, "_slerp", counter)
    r, p = tl.poses_at(t, step_s=VLP16_FIRING_SEQUENCE_S)
    # one slerp per firing sequence: every grid node from min(t) to max(t) is hit
    assert counter.evaluated == round((t.max() - t.min()) / VLP16_FIRING_SEQUENCE_S) + 1
    # each point's pose is the exact pose at most half a step away (plus float64 time resolution)
    half_step = VLP16_FIRING_SEQUENCE_S / 2 + 2 * np.spacing(T0)
    exact_r, exact_p = tl.rotation_at(t[::997]), tl.position_at(t[::997])
    angle = np.arccos(np.clip((np.einsum("nij,nij->n", r[::997], exact_r) - 1) / 2, -1, 1))
    rate = math.radians(3.0 * 0.3 + 2.0 * 0.5)  # bound on the angular rate of straight_drive
    assert np.all(angle <= rate * half_step + 1e-9)
    assert np.all(np.linalg.norm(p[::997] - exact_p, axis=1) <= STUDY_SPEED_MPS * half_step)
    assert angle.max() > 0  # the grid really is coarser than the queries


def test_pose_at_matches_attitude_and_position() -> None:
    tl = straight_drive()
    pose = tl.pose_at(T0 + 4.321)
    np.testing.assert_allclose(pose.attitude_deg, [float(a) for a in tl.attitude_at(T0 + 4.321)], atol=1e-9)
    np.testing.assert_allclose(pose.translation, tl.position_at(T0 + 4.321), atol=1e-12)
    assert matrix_to_attitude(pose.rotation)[2] == pytest.approx(HEADING)


def test_poses_at_empty() -> None:
    r, p = straight_drive().poses_at(np.array([]))
    assert r.shape == (0, 3, 3) and p.shape == (0, 3)


# ---------------------------------------------------------------- bad input


def samples(n: int = 5) -> dict:
    return dict(
        t_s=np.arange(n) * 0.02,
        roll_deg=np.zeros(n),
        pitch_deg=np.zeros(n),
        yaw_deg=np.zeros(n),
        position_enu=np.zeros((n, 3)),
    )


@pytest.mark.parametrize(
    ("change", "error", "match"),
    [
        ({"roll_deg": np.zeros(4)}, InsTimelineError, "length mismatch: t_s has 5 samples, roll_deg has 4"),
        ({"position_enu": np.zeros((6, 3))}, InsTimelineError, "position_enu has 6"),
        ({"position_enu": np.zeros((5, 2))}, InsTimelineError, r"shape \(N, 3\)"),
        (
            {"yaw_deg": np.array([0, 0, np.nan, 0, 0])},
            InsTimelineError,
            "yaw_deg: 1 value.* NaN or inf, first at sample 2",
        ),
        ({"t_s": np.array([0, 0.02, np.inf, 0.06, 0.08])}, InsTimelineError, "t_s: .*first at sample 2"),
        ({"position_enu": np.array([[0, 0, 0]] * 4 + [[0, np.nan, 0]])}, InsTimelineError, "sample 4"),
        ({"t_s": np.array([0, 0.02, 0.02, 0.06, 0.08])}, NonMonotonicTimeError, "duplicate time at sample 2"),
        (
            {"t_s": np.array([0, 0.02, 0.04, 0.03, 0.08])},
            NonMonotonicTimeError,
            "decreasing time at sample 3",
        ),
        ({"pitch_deg": np.array([0, 0, 0, 91.0, 0])}, InsTimelineError, "pitch_deg: 91.0 at sample 3"),
        ({"t_s": np.zeros((5, 1))}, InsTimelineError, "1-D array"),
        ({"max_gap_s": 0.0}, ConfigError, "max_gap_s"),
        ({"min_step_m": -1.0}, ConfigError, "min_step_m"),
    ],
)
def test_bad_samples_raise(change: dict, error: type[Exception], match: str) -> None:
    with pytest.raises(error, match=match):
        InsTimeline(**(samples() | change))


def test_too_few_samples() -> None:
    with pytest.raises(InsTimelineError, match="at least 2 INS samples, got 1"):
        InsTimeline(**samples(1))
    with pytest.raises(InsTimelineError, match="at least 2"):
        InsTimeline.from_geodetic([0.0], [0.0], [0.0], [0.0], [40.0], [-77.0], [100.0])


def test_from_geodetic_bad_input() -> None:
    with pytest.raises(InsTimelineError, match="lat_deg has 1"):
        InsTimeline.from_geodetic([0.0, 1.0], [0, 0], [0, 0], [0, 0], [40.0], [-77.0, -77.0], [1, 1])
    with pytest.raises(InsTimelineError, match=r"lat_deg: 95\.0 at sample 1"):
        InsTimeline.from_geodetic([0.0, 1.0], [0, 0], [0, 0], [0, 0], [40.0, 95.0], [-77.0, -77.0], [1, 1])
    with pytest.raises(NonMonotonicTimeError):
        InsTimeline.from_geodetic([1.0, 0.0], [0, 0], [0, 0], [0, 0], [40.0, 40.0], [-77.0, -77.0], [1, 1])


def test_out_of_coverage_never_extrapolates() -> None:
    tl = straight_drive(duration_s=2.0)
    for query in (tl.position_at, tl.rotation_at, tl.attitude_at, tl.distance_at, tl.poses_at, tl.pose_at):
        with pytest.raises(OutOfCoverageError, match="outside the INS coverage"):
            query(tl.t_start - 1e-3)
        with pytest.raises(OutOfCoverageError, match="outside the INS coverage"):
            query(tl.t_end + 1e-3)
    with pytest.raises(OutOfCoverageError, match="NaN"):
        tl.rotation_at(np.nan)
    with pytest.raises(OutOfCoverageError, match="track coverage"):
        tl.time_at_distance(tl.distance_m[-1] + 0.01)
    with pytest.raises(OutOfCoverageError, match="track coverage"):
        tl.time_at_distance(-0.01)
    with pytest.raises(OutOfCoverageError):
        tl.time_after(tl.t_start + 1.0, 2.44)  # the drive ends before the nozzle gets there
    with pytest.raises(OutOfCoverageError):
        tl.time_after(tl.t_start + 1.0, 2.44, method="constant_speed")
    # the edges themselves are covered
    assert tl.distance_at(tl.t_end) == pytest.approx(tl.distance_m[-1])
    assert float(tl.time_at_distance(0.0)) == tl.t_start


def test_gap_longer_than_limit() -> None:
    t = np.array([0.0, 0.02, 0.04, 0.5, 0.52])  # a 0.46 s dropout between 0.04 and 0.5
    x = t * 1.25
    tl = InsTimeline(
        t, np.zeros(5), np.zeros(5), np.zeros(5), np.column_stack([x, 0 * x, 0 * x]), max_gap_s=0.2
    )
    with pytest.raises(InsGapError, match=r"query time 0.3 falls in an INS gap of 0.460 s"):
        tl.rotation_at(0.3)
    with pytest.raises(InsGapError):
        tl.poses_at(np.array([0.01, 0.3]))
    with pytest.raises(InsGapError):
        tl.time_at_distance(0.3 * 1.25)
    tl.rotation_at(np.array([0.04, 0.5]))  # samples at the gap's edges are fine
    lenient = InsTimeline(
        t, np.zeros(5), np.zeros(5), np.zeros(5), np.column_stack([x, 0 * x, 0 * x]), max_gap_s=0.5
    )
    assert lenient.position_at(0.3)[0] == pytest.approx(0.375)


def test_bad_parameters() -> None:
    tl = straight_drive()
    with pytest.raises(ConfigError, match="unknown time_after method 'odometer'"):
        tl.time_after(T0 + 1, 1.0, method="odometer")
    with pytest.raises(ConfigError, match="d must be >= 0"):
        tl.time_after(T0 + 1, -1.0)
    with pytest.raises(ConfigError, match="speed_mps"):
        tl.time_after(T0 + 1, 1.0, method="constant_speed", speed_mps=0.0)
    with pytest.raises(ConfigError, match="step_s"):
        tl.poses_at(np.array([T0 + 1]), step_s=-1.0)


def test_pickle_round_trip_keeps_arrays_read_only() -> None:
    import pickle

    tl = InsTimeline(**samples(5), max_gap_s=0.5, min_step_m=0.01, origin=ORCHARD)
    back = pickle.loads(pickle.dumps(tl))
    np.testing.assert_array_equal(back.t_s, tl.t_s)
    assert (back.max_gap_s, back.min_step_m, back.origin) == (0.5, 0.01, ORCHARD)
    assert not back.t_s.flags.writeable
    np.testing.assert_allclose(back.rotation_at(0.03), tl.rotation_at(0.03), atol=0)
    assert "5 samples" in repr(tl)


def test_poses_at_grid_never_leaves_the_queries_span() -> None:
    tl = straight_drive(duration_s=1.0)
    # the last query rounds to a grid node 15 us past the end of coverage: it is clamped, not refused
    t = np.array([tl.t_end - 40e-6, tl.t_end])
    r, p = tl.poses_at(t, step_s=VLP16_FIRING_SEQUENCE_S)
    np.testing.assert_allclose(r[1], tl.rotation_at(tl.t_end), atol=1e-15)
    np.testing.assert_allclose(p[1], tl.position_at(tl.t_end), atol=1e-12)


def test_attitude_change_record_is_frozen() -> None:
    change = straight_drive().attitude_changes(T0 + 1.0, (2.44,))[0]
    with pytest.raises(AttributeError):
        change.d_roll_deg = 0.0  # type: ignore[misc]
