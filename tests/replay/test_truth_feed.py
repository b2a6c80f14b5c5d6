"""Truth poses handed on by the decoding process: one read of each chunk serves the LiDAR and the
truth, the window fed with them cuts the same stretches as one reading the file, and every way the
feed can fall short (not there yet, abandoned, too much queued, never taken up) ends in the file's
answer, never a tree left out or a different figure."""

from __future__ import annotations

import multiprocessing as mp
from pathlib import Path

import numpy as np
import pytest
from replay_fixtures import sim_drive

from recorder import logformat as lf
from replay import truth_window as tw
from replay.decode_worker import Decoding, scans_and_truth
from replay.indexed import ChunkRows, iter_indexed, iter_indexed_rows, iter_indexed_with_rows
from replay.lidar import iter_scans
from replay.messages import DriveFile
from replay.truth_stream import TruthTrack, iter_truth
from replay.truth_window import TruthFeed, TruthWindow


@pytest.fixture(scope="module")
def drive(sim_cache: Path) -> Path:
    return sim_drive(sim_cache, "site3")


def _trees(drive: Path) -> list[tuple[float, float, float]]:
    """(t_first, t_ref, ahead) of trees every 0.37 s along the drive, in time order."""
    batches = list(iter_truth(drive))
    t = np.concatenate([b.stamp_ns for b in batches]) / 1e9
    return [(t_ref - 0.1, float(t_ref), 2.0) for t_ref in np.arange(t[0] + 0.5, t[-1] - 4.0, 0.37)]


def _same(a: TruthTrack | None, b: TruthTrack | None) -> None:
    assert a is not None and b is not None
    np.testing.assert_array_equal(a.t_s, b.t_s)
    np.testing.assert_array_equal(a.rotation, b.rotation)
    np.testing.assert_array_equal(a.translation, b.translation)


def test_one_read_gives_the_messages_and_the_rows_of_each_reader(drive: Path) -> None:
    f = DriveFile.open(drive)
    items = iter_indexed_with_rows(
        drive, [lf.TOPIC_VELODYNE_PACKETS], [lf.TOPIC_TRUTH_POSE], summary=f.summary
    )
    assert items is not None
    items = list(items)
    messages = [m for m in items if not isinstance(m, ChunkRows)]
    rows = [r for r in items if isinstance(r, ChunkRows)]
    alone = iter_indexed(drive, [lf.TOPIC_VELODYNE_PACKETS])
    assert alone is not None
    assert messages == list(alone)
    by_rows = iter_indexed_rows(drive, [lf.TOPIC_TRUTH_POSE])
    assert by_rows is not None
    want = list(by_rows)
    assert len(rows) == len(want) > 1
    for a, b in zip(rows, want, strict=True):
        assert a.counts == b.counts
        assert [(g.topic, g.order.tolist(), g.log_time_ns.tolist()) for g in a.groups] == [
            (g.topic, g.order.tolist(), g.log_time_ns.tolist()) for g in b.groups
        ]
        for ga, gb in zip(a.groups, b.groups, strict=True):
            np.testing.assert_array_equal(ga.rows, gb.rows)
    # a chunk's rows come before its messages: the first item is the first chunk's truth
    assert isinstance(items[0], ChunkRows)


@pytest.mark.parametrize("ahead_s", [2.0, 5.0])
def test_rows_come_ahead_of_the_messages_read_with_them(drive: Path, ahead_s: float) -> None:
    f = DriveFile.open(drive)
    items = iter_indexed_with_rows(
        drive, [lf.TOPIC_VELODYNE_PACKETS], [lf.TOPIC_TRUTH_POSE], ahead_s=ahead_s, summary=f.summary
    )
    assert items is not None
    items = list(items)
    truth_ns = np.concatenate([g.log_time_ns for r in items if isinstance(r, ChunkRows) for g in r.groups])
    last = int(truth_ns.max())
    seen = -1
    checked = 0
    for item in items:
        if isinstance(item, ChunkRows):
            seen = max(seen, max(int(g.log_time_ns.max()) for g in item.groups))
        elif item[1] + (ahead_s + 1.0) * 1e9 < last:  # not in the drive's last stretch, read out at the end
            assert seen >= item[1] + ahead_s * 1e9
            checked += 1
    assert checked >= 10
    # and the same messages in the same order as without reading ahead
    alone = iter_indexed(drive, [lf.TOPIC_VELODYNE_PACKETS])
    assert alone is not None
    assert [m for m in items if not isinstance(m, ChunkRows)] == list(alone)


def test_scans_and_truth_are_the_readers_own(drive: Path) -> None:
    f = DriveFile.open(drive)
    items = scans_and_truth(f)
    assert items is not None
    got = list(items)
    scans = [s for s in got if not isinstance(s, lf.PoseArrays)]
    poses = [p for p in got if isinstance(p, lf.PoseArrays)]
    want = list(iter_scans(drive))
    assert len(scans) == len(want) >= 40
    for a, b in zip(scans, want, strict=True):
        assert (a.index, a.stamp_ns, a.t0_s, a.n_packets) == (b.index, b.stamp_ns, b.t0_s, b.n_packets)
        assert np.array_equal(a.points, b.points) and np.array_equal(a.dt_s, b.dt_s)
    truth = list(iter_truth(drive))
    assert len(poses) == len(truth)
    for a, b in zip(poses, truth, strict=True):
        assert np.array_equal(a.stamp_ns, b.stamp_ns) and np.array_equal(a.translation, b.translation)
        assert np.array_equal(a.quaternion_xyzw, b.quaternion_xyzw)
    recovering = DriveFile.open(drive, recover=True)
    assert scans_and_truth(recovering) is None  # no indexes read: nothing to hand on


def test_a_fed_window_cuts_the_files_stretches(drive: Path) -> None:
    batches = list(iter_truth(drive))
    feed = TruthFeed()
    fed, read = TruthWindow(drive, feed=feed), TruthWindow(drive)
    added = 0
    for tree in _trees(drive):
        while not fed.ready_for(*tree):
            assert added < len(batches), "the whole drive is there and still not ready"
            feed.add(batches[added])
            added += 1
        _same(fed.span(*tree), read.span(*tree))
    assert 1 < added < len(batches)  # read as the trees needed it, not all at once
    while added < len(batches):
        feed.add(batches[added])
        added += 1
    feed.end()
    assert fed.ready_for(*_trees(drive)[-1])
    assert fed.passes == 1 and feed.ended and not feed.abandoned


def test_not_ready_until_the_stretch_arrives_then_ready_at_the_end(drive: Path) -> None:
    batches = list(iter_truth(drive))
    feed = TruthFeed()
    window = TruthWindow(drive, feed=feed)
    tree = _trees(drive)[-1]
    assert not window.ready_for(*tree)
    feed.add(batches[0])
    assert not window.ready_for(*tree)
    feed.end()  # the drive has ended: what there is, is all there is
    assert window.ready_for(*tree)


@pytest.mark.parametrize("how", ["abandoned", "asked early", "too much queued"])
def test_a_feed_falling_short_gives_the_files_answer(
    drive: Path, how: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    batches = list(iter_truth(drive))
    trees = _trees(drive)
    feed = TruthFeed()
    window, read = TruthWindow(drive, feed=feed), TruthWindow(drive)
    feed.add(batches[0])
    if how == "abandoned":
        feed.abandon()
        assert window.ready_for(*trees[0])  # the file has it
    elif how == "too much queued":
        monkeypatch.setattr(tw, "MAX_FED_POSES", len(batches[0]) + len(batches[1]) - 1)
        feed.add(batches[1])
        assert feed.abandoned
        feed.add(batches[2])  # no more is kept
        assert feed.take() is None
    for tree in trees:  # "asked early": span before the feed has the stretch
        _same(window.span(*tree), read.span(*tree))
    # given up before the window's first pass: the file's only; else the feed's, then the file's
    assert window.passes == (2 if how == "asked early" else 1)
    assert feed.abandoned and not feed.ended


def test_the_decoding_hands_on_the_truth_of_the_whole_drive_only(drive: Path) -> None:
    others = set(mp.active_children())
    decoding = Decoding(DriveFile.open(drive), with_times=True, with_truth=True)
    try:
        feed = decoding.take_truth_feed()
        assert feed is not None and decoding.take_truth_feed() is None  # one reader
        scans = list(decoding.scans())
        assert feed.ended
        got = []
        while (batch := feed.take()) is not None:
            got.append(batch)
    finally:
        decoding.close()
    want = list(iter_truth(drive))
    assert len(scans) >= 40 and len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(a.stamp_ns, b.stamp_ns) and np.array_equal(a.quaternion_xyzw, b.quaternion_xyzw)
    stamps = [s.stamp_ns for s in iter_scans(drive)]
    windowed = Decoding(DriveFile.open(drive), start_ns=stamps[1], with_truth=True)
    try:
        assert windowed.take_truth_feed() is None  # a window's truth goes beyond it: read the file
    finally:
        windowed.close()
    assert not set(mp.active_children()) - others


def test_a_feed_given_up_on_still_drains_the_decodings_queue(
    drive: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Too much queued (a long stretch without trees): the feed gives up, and what the decoding
    still hands on is read and dropped, so its queue never fills and every scan comes."""
    monkeypatch.setattr(tw, "MAX_FED_POSES", 10)
    others = set(mp.active_children())
    decoding = Decoding(DriveFile.open(drive), with_times=True, with_truth=True)
    feed = decoding.take_truth_feed()
    assert feed is not None
    try:
        n = sum(1 for _ in decoding.scans())
    finally:
        decoding.close()
    assert n == len(list(iter_scans(drive))) and feed.abandoned and feed.take() is None
    assert not set(mp.active_children()) - others


def test_a_decoding_ended_early_abandons_its_feed(drive: Path) -> None:
    decoding = Decoding(DriveFile.open(drive), with_times=True, with_truth=True)
    feed = decoding.take_truth_feed()
    assert feed is not None
    try:
        scans = decoding.scans()
        next(scans)
    finally:
        decoding.close()
    assert feed.abandoned and not feed.ended
    window = TruthWindow(drive, feed=feed)
    _same(window.span(*_trees(drive)[0]), TruthWindow(drive).span(*_trees(drive)[0]))


class _FedSource:
    """A drive whose engine window is fed by ``feed`` (what the decoding started ahead does)."""

    def __init__(self, drive: Path, feed: TruthFeed) -> None:
        from replay.source import DriveSource

        self._inner = DriveSource.open(drive)
        self._feed = feed
        self.asked_fed = 0
        self.not_ready = 0  # answers of ready_for that held a tree back

    def __getattr__(self, name: str) -> object:
        return getattr(self._inner, name)

    def truth_window(self, *, fed: bool = False) -> TruthWindow | None:
        self.asked_fed += fed
        window = TruthWindow(self._inner.file, feed=self._feed if fed else None)
        ready_for = window.ready_for

        def noted(*args: float) -> bool:
            ready = ready_for(*args)
            self.not_ready += not ready
            return ready

        window.ready_for = noted  # type: ignore[method-assign]
        return window


def _rows(out: object) -> list[tuple[object, ...]]:
    from replay.engine import ReplayOutput

    assert isinstance(out, ReplayOutput)
    return [
        (o.result.tree_id, o.result.distance_m, o.error_corrected_m, o.offtarget_residual_pct)
        for o in out.outcomes
    ]


@pytest.mark.slow
def test_trees_wait_for_their_truth_and_none_is_left_out(drive: Path) -> None:
    """Fed as the scans are read, each tree goes on once its truth is there; a feed that never
    comes (nor ends) holds the trees only until the drive has been read: then the file serves them.
    Every tree is scored, with the figures of a replay reading the file."""
    from replay.engine import ReplayConfig, run_replay
    from replay.source import DriveSource

    config = ReplayConfig(workers=0, keep_points=False)
    want = run_replay(DriveSource.open(drive), config)
    assert want.stats.trees_processed >= 5

    batches = list(iter_truth(drive))
    feed = TruthFeed()
    source = _FedSource(drive, feed)
    scans = source._inner.scans

    def fed_scans(**kw: object) -> object:  # a chunk's truth just ahead of its scans, as the decoding
        left = list(batches)
        for scan in scans(**kw):
            while left and left[0].stamp_ns[0] / 1e9 <= scan.t0_s:
                feed.add(left.pop(0))
            yield scan
        for batch in left:
            feed.add(batch)
        feed.end()

    source.scans = fed_scans  # type: ignore[method-assign]
    got = run_replay(source, config)  # type: ignore[arg-type]
    assert source.asked_fed == 1 and feed.ended and not feed.abandoned
    assert source.not_ready > 0  # trees did wait for their truth
    assert _rows(got) == _rows(want)

    silent = _FedSource(drive, TruthFeed())  # never fed, never ended
    got = run_replay(silent, config)  # type: ignore[arg-type]
    assert _rows(got) == _rows(want)
