"""``/prescription``: the CDR codec (bytes of the ROS 2 serializer, round trip), and the session
writing what a live consumer submits from another thread."""

from __future__ import annotations

import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap_ros2._dynamic import serialize_dynamic

from recorder import logformat as lf
from recorder.reading import open_drive
from recorder.sources.session import RecordConfig, RecordingSession

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
i64 = st.integers(min_value=-(2**63), max_value=2**63 - 1)
texts = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=0x2FF), max_size=12)


def message(index: int = 3, sent_ns: int = 1_700_000_000_000_000_000, n: int = 6) -> lf.PrescriptionMsg:
    return lf.PrescriptionMsg(
        stamp_ns=1_621_521_004_000_000_000,
        row_start_m=0.25 * index,
        row_end_m=0.25 * (index + 1),
        distance_m=2.44,
        model="rigid",
        slice_index=index,
        t_arrive_ns=sent_ns + 120_000_000,
        sent_ns=sent_ns,
        lead_ms=120.0,
        pose_age_ms=8.5,
        z_min_m=tuple(0.5 + 0.5 * k for k in range(n)),
        z_max_m=tuple(1.0 + 0.5 * k for k in range(n)),
        rate_pct=(0.0, 30.0, 60.0, 100.0, 100.0, 0.0)[:n],
        density_pts_m2=(0.0, 25.0, 90.0, 250.0, 300.0, 1.0)[:n],
    )


@settings(max_examples=40, deadline=None)
@given(
    stamp=st.integers(min_value=0, max_value=2**31 * 10**9 - 1),
    floats=st.lists(finite, min_size=5, max_size=5),
    model=texts,
    ints=st.lists(i64, min_size=3, max_size=3),
    sections=st.lists(st.tuples(finite, finite, finite, finite), max_size=8),
)
def test_prescription_bytes_identical_to_ros2_serializer_and_round_trip(stamp, floats, model, ints, sections):
    start, end, distance, lead, age = floats
    cols = tuple(tuple(s[k] for s in sections) for k in range(4))
    msg = lf.PrescriptionMsg(stamp, start, end, distance, model, *ints, lead, age, *cols)
    data = lf.encode_prescription(msg)
    sec, nsec = divmod(stamp, 1_000_000_000)
    ref = serialize_dynamic(lf.SCHEMA_PRESCRIPTION, lf.MSGDEFS[lf.SCHEMA_PRESCRIPTION])[
        lf.SCHEMA_PRESCRIPTION
    ](
        {
            "header": {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": ""},
            "row_start_m": start,
            "row_end_m": end,
            "distance_m": distance,
            "model": model,
            "slice_index": ints[0],
            "t_arrive_ns": ints[1],
            "sent_ns": ints[2],
            "lead_ms": lead,
            "pose_age_ms": age,
            "z_min_m": list(cols[0]),
            "z_max_m": list(cols[1]),
            "rate_pct": list(cols[2]),
            "density_pts_m2": list(cols[3]),
        }
    )
    assert data == ref
    assert lf.decode_prescription(data) == msg
    assert lf.DECODERS[lf.SCHEMA_PRESCRIPTION](data) == msg
    assert lf.TOPIC_SCHEMAS[lf.TOPIC_PRESCRIPTION] == lf.SCHEMA_PRESCRIPTION


def test_section_arrays_of_different_lengths_are_refused():
    with pytest.raises(lf.LogFormatError, match="section arrays differ"):
        lf.PrescriptionMsg(0, 0.0, 0.25, 2.44, "rigid", 0, 0, 0, 0.0, 0.0, (0.5,), (1.0,), (), ())


def test_a_truncated_prescription_names_the_field():
    data = lf.encode_prescription(message())
    with pytest.raises(lf.LogFormatError, match=r"rate_pct|z_max_m|density"):
        lf.decode_prescription(data[:-20])


def test_the_session_writes_what_a_consumer_submits_from_another_thread(tmp_path):
    out = tmp_path / "drive.mcap"
    session = RecordingSession(RecordConfig(out, duration_s=30.0))
    runner = threading.Thread(target=session.run)
    runner.start()
    try:
        senders = [
            threading.Thread(
                target=lambda k=k: [session.submit(message(10 * k + i, 1000 * k + i)) for i in range(10)]
            )
            for k in range(3)
        ]
        for s in senders:
            s.start()
        for s in senders:
            s.join(timeout=10)
    finally:
        session.stop()
        runner.join(timeout=30)
    assert not runner.is_alive()
    session.submit(message())  # after the close: counted, not written
    assert session.prescriptions_written == 30 and session.submitted_late == 1
    with open_drive(out) as d:
        got = sorted(lf.decode_prescription(m.data).slice_index for m in d.messages([lf.TOPIC_PRESCRIPTION]))
        assert d.message_counts()[lf.TOPIC_PRESCRIPTION] == 30
    assert got == list(range(30))


def test_an_observer_ending_after_the_sources_still_gets_its_messages_written(tmp_path):
    out = tmp_path / "drive.mcap"
    session = RecordingSession(RecordConfig(out, duration_s=30.0))

    class LateWriter:
        def on_lidar_packet(self, receive_ns: int, payload: bytes) -> None: ...
        def on_ins_solution(self, receive_ns: int, solution: object) -> None: ...
        def on_status(self, snapshot: object) -> None: ...
        def on_end(self) -> None:
            for i in range(5):
                session.submit(message(i))

    session.add_observer(LateWriter())  # type: ignore[arg-type]
    runner = threading.Thread(target=session.run)
    runner.start()
    session.stop()
    runner.join(timeout=30)
    assert session.prescriptions_written == 5
    with open_drive(out) as d:
        assert d.message_counts()[lf.TOPIC_PRESCRIPTION] == 5


def test_info_lists_the_recorders_warnings_once_each_with_their_seconds(tmp_path):
    from recorder.info import drive_info, format_info
    from recorder.writer import DriveWriter

    out = tmp_path / "drive.mcap"
    with DriveWriter(out) as w:
        for k, warnings in enumerate(
            [(), ("lidar silent 2 s",), ("lidar silent 3 s", "PPS lock lost (synchronizing)"), ()]
        ):
            w.write_status(
                1_000_000_000 * (k + 1), lf.RecorderStatus(1_000_000_000 * (k + 1), warnings=warnings)
            )
        w.write_prescription(5_000_000_000, message())
    info = drive_info(out)
    assert info.status_warnings == ("lidar silent 2 s (2 s)", "PPS lock lost (synchronizing) (1 s)")
    text = format_info(info)
    assert "recorder warnings: lidar silent 2 s (2 s); PPS lock lost (synchronizing) (1 s)" in text
    assert "/prescription" in text and "canopycorr_msgs/msg/Prescription" in text
