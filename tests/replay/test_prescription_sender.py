"""Prescriptions on the wire and on time: the datagram, the target, the scheduler, the prescriber's
sends at arrival minus lead (late ones counted), empty slices between full ones."""

from __future__ import annotations

import json
import math
import socket
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from canopycorr.geodesy import LocalTangentPlane
from recorder import logformat as lf
from recorder.records import InsSolution
from replay.errors import ReplayInputError
from replay.live_feed import LiveFeed
from replay.live_prescriber import SEND_MARGIN_S, LivePrescriber
from replay.live_timeline import LiveTimeline
from replay.prescribe import PrescriptionConfig
from replay.prescription_sender import (
    PrescriptionTargetError,
    SendScheduler,
    UdpSender,
    datagram,
    parse_datagram,
    parse_target,
)
from replay.slices import SliceCloud

ORIGIN = LocalTangentPlane(39.9390, -77.2568, 180.0)
SPEED = 1.25
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
ns = st.integers(min_value=0, max_value=2**62)


@settings(max_examples=50, deadline=None)
@given(
    start=finite,
    distance=st.floats(0.1, 20.0),
    index=st.integers(-(2**40), 2**40),
    times=st.lists(ns, min_size=3, max_size=3),
    lead=finite,
    age=finite,
    sections=st.lists(st.tuples(finite, finite, st.floats(0, 100), st.floats(0, 1e6)), max_size=8),
)
def test_a_datagram_round_trips(start, distance, index, times, lead, age, sections):
    cols = tuple(tuple(s[k] for s in sections) for k in range(4))
    msg = lf.PrescriptionMsg(
        times[0], start, start + 0.25, distance, "rigid", index, times[1], times[2], lead, age, *cols
    )
    data = datagram(msg)
    body = json.loads(data)
    assert isinstance(body["t_arrive_ns"], int) and isinstance(body["sent_ns"], int)
    assert {"row_start_m", "row_end_m", "distance_m", "lead_ms", "pose_age_ms", "sections"} <= body.keys()
    back = parse_datagram(data)
    assert (
        back.t_arrive_ns == msg.t_arrive_ns and back.sent_ns == msg.sent_ns and back.stamp_ns == msg.stamp_ns
    )
    assert back.lead_ms == pytest.approx(msg.lead_ms, abs=1e-3)
    assert back.pose_age_ms == pytest.approx(msg.pose_age_ms, abs=1e-3)
    assert (back.z_min_m, back.z_max_m, back.rate_pct) == cols[:3]
    assert back.density_pts_m2 == pytest.approx(cols[3], abs=1e-3)


def test_a_broken_datagram_is_one_error():
    with pytest.raises(ReplayInputError, match="not a prescription datagram"):
        parse_datagram(b'{"row_start_m": 1}')


@pytest.mark.parametrize(
    "url",
    ["tcp://127.0.0.1:5000", "udp://127.0.0.1", "udp://127.0.0.1:0", "udp://:5000", "udp://h:99999", "5000"],
)
def test_a_target_that_is_not_udp_host_port_is_refused(url):
    with pytest.raises(PrescriptionTargetError, match="udp://HOST:PORT"):
        parse_target(url)


def test_a_datagram_reaches_a_loopback_receiver():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    tx = UdpSender(f"udp://127.0.0.1:{rx.getsockname()[1]}")
    try:
        assert tx.send(b"{}") and tx.sent == 1 and tx.errors == 0
        assert rx.recv(100) == b"{}"
    finally:
        tx.close()
        rx.close()


def test_the_scheduler_runs_jobs_in_due_order_not_before_their_time_and_again_when_asked():
    sched = SendScheduler(time.time_ns)
    ran: list[tuple[str, int, bool]] = []
    now = time.time_ns()
    calls = {"again": 0}

    def job(name: str):
        def run(final: bool) -> int | None:
            ran.append((name, time.time_ns(), final))
            if name == "again" and calls["again"] == 0:
                calls["again"] += 1
                return time.time_ns() + 20_000_000
            return None

        return run

    sched.at(now + 60_000_000, job("b"))
    sched.at(now + 30_000_000, job("a"))
    sched.at(now - 1, job("again"))
    sched.at(now + 60_000_000_000, job("late"))  # a minute away: run at the close
    deadline = time.monotonic() + 5
    while len(ran) < 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert [r[0] for r in ran] == ["again", "again", "a", "b"]
    due = {"a": now + 30_000_000, "b": now + 60_000_000}
    assert all(t >= due[n] for n, t, _ in ran if n in due)
    assert sched.close()
    assert ran[-1][0] == "late" and ran[-1][2] is True  # closing runs the waiting job at once, final
    assert sched.runs == 5


# --- the prescriber on a synthetic stream -------------------------------------------------------------


class Stream:
    """INS at 50 Hz on the host clock (device time = host time), driving east at 1.25 m/s, into a
    feed and a live timeline, from 1 s in the past until stopped."""

    def __init__(self) -> None:
        self.feed = LiveFeed()
        self.timeline = LiveTimeline()
        self.t0 = time.time_ns() - 1_000_000_000
        self.n = 0
        self._stop = threading.Event()
        self.lock = threading.Lock()
        while self.t0 + self.n * 20_000_000 <= time.time_ns():
            self._add()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def distance_at(self, t_ns: int) -> float:
        return SPEED * (t_ns - self.t0) / 1e9

    def _add(self) -> None:
        t = self.t0 + self.n * 20_000_000
        lat, lon, alt = ORIGIN.to_lla([self.distance_at(t), 0.0, 0.0])
        sol = InsSolution(t, 0.0, 0.0, 90.0, float(lat), float(lon), float(alt))
        self.feed.on_ins_solution(t, sol)
        with self.lock:
            self.timeline.add(t / 1e9, 0.0, 0.0, 90.0, float(lat), float(lon), float(alt))
        self.n += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            while self.t0 + self.n * 20_000_000 <= time.time_ns():
                self._add()
            time.sleep(0.002)

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(timeout=5)


@pytest.fixture
def stream():
    s = Stream()
    try:
        yield s
    finally:
        s.stop()


def prescriber(stream: Stream, sent: list[lf.PrescriptionMsg]) -> tuple[LivePrescriber, SendScheduler]:
    sched = SendScheduler(time.time_ns)
    config = PrescriptionConfig(distances_m=(2.44,), models=("rigid",))
    p = LivePrescriber(config, "rigid", stream.feed, stream.timeline, time.time_ns, sched, submit=sent.append)
    with stream.lock:
        p._publish_odometer()
    return p, sched


def test_a_slice_is_sent_at_its_arrival_minus_the_lead_and_the_margin(stream):
    sent: list[lf.PrescriptionMsg] = []
    p, sched = prescriber(stream, sent)
    arrive_ns = time.time_ns() + 600_000_000
    start = stream.distance_at(arrive_ns) - 2.44  # the nozzle, 2.44 m behind, reaches it then
    index = math.floor(start / 0.25)
    p._schedule(SliceCloud(index, index * 0.25, (index + 1) * 0.25, ()))
    deadline = time.monotonic() + 5
    while not sent and time.monotonic() < deadline:
        time.sleep(0.01)
    assert sched.close()
    (msg,) = sent
    true_arrive = stream.t0 + round((index * 0.25 + 2.44) / SPEED * 1e9)
    assert abs(msg.t_arrive_ns - true_arrive) < 10e6  # predicted within 10 ms
    want_sent = msg.t_arrive_ns - round((0.1 + SEND_MARGIN_S) * 1e9)
    assert want_sent - 2e6 <= msg.sent_ns <= want_sent + 30e6  # on time, give or take the work
    assert msg.lead_ms >= 100.0 and 0.0 <= msg.pose_age_ms <= 50.0
    assert msg.rate_pct == (0.0,) * 6 and p.counts.late == 0 and p.counts.empty == 1


def test_a_slice_too_close_is_sent_at_once_and_counted_late(stream):
    sent: list[lf.PrescriptionMsg] = []
    p, sched = prescriber(stream, sent)
    start = stream.distance_at(time.time_ns() + 40_000_000) - 2.44  # arrives in 40 ms
    index = math.floor(start / 0.25)  # starts at or before: arrives within 40 ms
    t_asked = time.time_ns()
    p._schedule(SliceCloud(index, index * 0.25, (index + 1) * 0.25, ()))
    deadline = time.monotonic() + 5
    while not sent and time.monotonic() < deadline:
        time.sleep(0.005)
    assert sched.close()
    (msg,) = sent
    assert msg.sent_ns - t_asked < 50e6 and msg.lead_ms < 100.0
    assert p.counts.late == 1 and p.counts.total == 1


def test_the_empty_slices_between_two_full_ones_are_sent_too_and_those_not_due_at_the_end_are_not(stream):
    sent: list[lf.PrescriptionMsg] = []
    p, sched = prescriber(stream, sent)
    # Due about 0.9 s from now: time enough for the three schedules below on a loaded machine (with
    # 0.3 s, a hiccup of the suite's other workers made the first one late once).
    first = math.floor((stream.distance_at(time.time_ns() + 1_000_000_000) - 2.44) / 0.25)
    p._schedule(SliceCloud(first, first * 0.25, (first + 1) * 0.25, ()))
    p._schedule(SliceCloud(first + 3, (first + 3) * 0.25, (first + 4) * 0.25, ()))
    p._schedule(SliceCloud(first + 40, (first + 40) * 0.25, (first + 41) * 0.25, ()))  # 8 s away
    deadline = time.monotonic() + 5
    while len(sent) < 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert sched.close()
    assert sorted(m.slice_index for m in sent) == [first, first + 1, first + 2, first + 3]
    assert p.counts.unsent == 37 and p.counts.late == 0  # the 37 slices up to first + 40 were not due
