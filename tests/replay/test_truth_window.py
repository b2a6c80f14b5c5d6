"""The truth window: the poses a tree needs, read lazily in one pass, the same values as the whole
track, bounded in length whatever the drive's, and clear errors for bad truth messages."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from replay_fixtures import sim_drive
from test_reader_batch import _pose_payloads, _write

from recorder import logformat as lf
from replay.reader import ReplayInputError, read_truth
from replay.truth import TruthPoses
from replay.truth_window import AHEAD_MARGIN_M, SPAN_BEFORE_S, TruthWindow, has_truth, iter_truth


def _poses(window: TruthWindow, t_first: float, t_ref: float, ahead: float) -> TruthPoses | None:
    span = window.span(t_first, t_ref, ahead)
    return None if span is None else TruthPoses(span.t_s, span.rotation, span.translation)


@pytest.fixture(scope="module")
def drive(sim_cache: Path) -> Path:
    return sim_drive(sim_cache, "site3")


@pytest.mark.parametrize("recover", [False, True], ids=["indexed", "recover"])
def test_batches_hold_the_whole_track_in_order(drive: Path, recover: bool) -> None:
    whole = read_truth(drive)
    assert whole is not None
    batches = list(iter_truth(drive, recover=recover))
    assert len(batches) > 1
    stamps = np.concatenate([b.stamp_ns for b in batches])
    assert stamps.size == whole.t_s.size == 2001  # 10 s at 200 Hz
    np.testing.assert_array_equal(stamps / 1e9, whole.t_s)
    np.testing.assert_array_equal(np.concatenate([b.translation for b in batches]), whole.translation)


def test_window_poses_equal_the_whole_track_and_stay_short(drive: Path) -> None:
    whole_track = read_truth(drive)
    assert whole_track is not None
    whole = TruthPoses(whole_track.t_s, whole_track.rotation, whole_track.translation)
    window = TruthWindow(drive)
    t0, t1 = float(whole_track.t_s[0]), float(whole_track.t_s[-1])
    longest = 0.0
    for t_ref in np.arange(t0 + 0.5, t1 - 4.0, 0.37):
        poses = _poses(window, t_ref - 0.1, t_ref, 2.0)
        assert poses is not None
        span = window.span_s
        assert span is not None and span[0] <= t_ref - 0.1 and poses.time_after(t_ref, 2.0) <= span[1]
        longest = max(longest, span[1] - span[0])
        q = np.linspace(t_ref - 0.1, t_ref + 0.2, 7)
        rot_w, pos_w = poses.poses(q)
        rot_a, pos_a = whole.poses(q)
        np.testing.assert_allclose(rot_w, rot_a, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(pos_w, pos_a)
        assert poses.time_after(t_ref, 2.0) == pytest.approx(whole.time_after(t_ref, 2.0), abs=1e-9)
    assert window.passes == 1  # one pass through the file for trees in time order
    assert longest < 12.0  # a few seconds around each tree, not the 10 s drive: bounded


def test_an_earlier_tree_starts_the_pass_again(drive: Path) -> None:
    t = read_truth(drive)
    assert t is not None
    window = TruthWindow(drive)
    t_mid = float(t.t_s[0]) + 7.0
    assert window.span(t_mid, t_mid, 1.0) is not None
    assert window.passes == 1
    early = float(t.t_s[0]) + 1.0
    poses = window.span(early, early, 1.0)
    assert window.passes == 2
    assert poses is not None and poses.t_s[0] <= early


def test_the_end_of_the_drive_cuts_the_window_short(drive: Path) -> None:
    t = read_truth(drive)
    assert t is not None
    last = float(t.t_s[-1])
    poses = TruthWindow(drive).span(last - 1.0, last - 1.0, 50.0)  # 50 m: past the end
    assert poses is not None and poses.t_s[-1] == last


def test_a_drive_without_truth(tmp_path: Path) -> None:
    path = tmp_path / "no-truth.mcap"
    _write(path, [], [])
    assert not has_truth(path)
    assert TruthWindow(path).span(0.0, 0.0, 1.0) is None


def test_out_of_order_stamps_within_a_batch_are_sorted(tmp_path: Path) -> None:
    path = tmp_path / "shuffled.mcap"
    _write(path, [], _pose_payloads(90))  # stamps in a shuffled order, all distinct
    batches = list(iter_truth(path))
    assert len(batches) > 1 and sum(b.stamp_ns.size for b in batches) == 90
    # Each batch sorted; a stamp not after every earlier one is left out.
    stream = np.concatenate([np.sort(b.stamp_ns) for b in batches])
    expected = stream[stream > np.maximum.accumulate(np.concatenate([[-1], stream]))[:-1]]
    poses = TruthWindow(path).span(-1.0, 0.0, 1e9)
    assert poses is not None
    np.testing.assert_array_equal(poses.t_s, expected / 1e9)


@pytest.mark.parametrize("recover", [False, True], ids=["indexed", "recover"])
def test_a_bad_truth_message_is_named(tmp_path: Path, recover: bool) -> None:
    poses = _pose_payloads(40)
    poses[17] = poses[17][:40]
    path = tmp_path / "bad.mcap"
    written = _write(path, [], poses)
    t_bad = [t for topic, t in written if topic == lf.TOPIC_TRUTH_POSE][17]
    with pytest.raises(ReplayInputError, match=f"/truth/pose at log time {t_bad} ns: .*while reading pose"):
        TruthWindow(path, recover=recover).span(-1.0, 0.0, 1e9)


def test_a_tree_span_depends_on_the_tree_only(drive: Path) -> None:
    t = read_truth(drive)
    assert t is not None
    t_ref = float(t.t_s[0]) + 4.0
    fresh = TruthWindow(drive).span(t_ref - 0.1, t_ref, 2.0)
    walked = TruthWindow(drive)
    for earlier in np.arange(float(t.t_s[0]) + 0.5, t_ref, 0.5):
        walked.span(earlier - 0.1, earlier, 2.0)
    again = walked.span(t_ref - 0.1, t_ref, 2.0)
    assert fresh is not None and again is not None
    for a, b in (
        (fresh.t_s, again.t_s),
        (fresh.rotation, again.rotation),
        (fresh.translation, again.translation),
    ):
        np.testing.assert_array_equal(a, b)
    # It starts just before the first point and ends once the track is 2 m (+ margin) past t_ref.
    assert fresh.t_s[0] <= t_ref - 0.1 < fresh.t_s[1] + SPAN_BEFORE_S
    poses = TruthPoses(fresh.t_s, fresh.rotation, fresh.translation)
    assert poses.time_after(t_ref, 2.0) < fresh.t_s[-1]
    steps = np.linalg.norm(np.diff(fresh.translation, axis=0), axis=1)
    i = int(np.searchsorted(fresh.t_s, t_ref)) - 1
    assert steps[i:].sum() > 2.0 + AHEAD_MARGIN_M >= steps[i:-1].sum()
