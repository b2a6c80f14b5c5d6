"""Reading the INS and truth tracks through the batch decoders: the same arrays, bit for bit, as
decoding every message on its own, and the same named errors for bad messages."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer
from replay_fixtures import sim_drive
from scipy.spatial.transform import Rotation

from recorder import logformat as lf
from recorder.reading import DamagedDriveError
from recorder.records import InsSolution
from replay.indexed import iter_indexed, iter_indexed_rows
from replay.reader import (
    NoInsError,
    ReplayInputError,
    iter_messages,
    read_ins,
    read_truth,
)

T0 = 1_700_000_000_000_000_000


def per_message(
    path: Path, *, recover: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """INS log times, device times and values, truth times, rotations and translations, one message at a time
    with the per-message decoders (the reference the batch path must match)."""
    ins_t: list[int] = []
    ins_v: list[tuple[float, ...]] = []
    ins_dev: list[int] = []
    pose_t: list[int] = []
    pose_v: list[np.ndarray] = []
    for raw in iter_messages(path, [lf.TOPIC_INS_SOLUTION, lf.TOPIC_TRUTH_POSE], recover=recover):
        if raw.topic == lf.TOPIC_INS_SOLUTION:
            s = lf.decode_ins_solution(raw.data)
            ins_t.append(raw.log_time_ns)
            ins_dev.append(s.device_time_ns)
            ins_v.append((s.roll_deg, s.pitch_deg, s.yaw_deg, s.latitude_deg, s.longitude_deg, s.altitude_m))
        else:
            m = lf.decode_pose_stamped(raw.data)
            pose_t.append(m.stamp_ns)
            pose_v.append(np.concatenate([m.quaternion_xyzw, m.translation]))
    t = np.asarray(pose_t, dtype=np.int64)
    v = np.asarray(pose_v, dtype=np.float64).reshape(-1, 7)
    order = np.argsort(t, kind="stable")
    rot = Rotation.from_quat(v[order, :4]).as_matrix()
    return (
        np.asarray(ins_t, dtype=np.int64),
        np.asarray(ins_dev, dtype=np.int64),
        np.asarray(ins_v).reshape(-1, 6),
        t[order] / 1e9,
        rot,
        v[order, 4:],
    )


def assert_same(path: Path, *, recover: bool) -> None:
    ins_t, ins_dev, ins_v, truth_t, truth_r, truth_p = per_message(path, recover=recover)
    samples, track = read_ins(path, recover=recover), read_truth(path, recover=recover)
    assert samples.source == lf.TOPIC_INS_SOLUTION
    assert samples.t_ns.dtype == np.int64 and np.array_equal(samples.t_ns, ins_dev)  # device time
    assert samples.receive_ns.dtype == np.int64 and np.array_equal(samples.receive_ns, ins_t)
    assert samples.values.tobytes() == ins_v.tobytes()
    assert track is not None
    assert track.t_s.tobytes() == truth_t.tobytes()
    assert track.rotation.tobytes() == truth_r.tobytes()
    assert track.translation.tobytes() == truth_p.tobytes()


@pytest.mark.parametrize("recover", [False, True], ids=["indexed", "recover"])
def test_simulated_drive_reads_bit_for_bit_as_message_by_message(sim_cache: Path, recover: bool) -> None:
    drive = sim_drive(sim_cache, "site2")
    assert_same(drive, recover=recover)
    samples, track = read_ins(drive, recover=recover), read_truth(drive, recover=recover)
    assert track is not None
    assert len(samples) == 501 and track.t_s.size == 2001  # 10 s at 50 Hz and 200 Hz, both ends


def test_indexed_rows_hold_the_messages_iter_indexed_yields(sim_cache: Path) -> None:
    drive = sim_drive(sim_cache, "site2")
    topics = [lf.TOPIC_INS_SOLUTION, lf.TOPIC_TRUTH_POSE]
    one_by_one = iter_indexed(drive, topics)
    assert one_by_one is not None
    expected: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
    for topic, t, data in one_by_one:
        expected[topic].append((t, data))
    for threads in (1, 2):
        chunks = iter_indexed_rows(drive, topics, threads=threads)
        assert chunks is not None
        got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in topics}
        n_chunks = 0
        for chunk in chunks:
            n_chunks += 1
            part: dict[str, list[tuple[int, bytes] | None]] = {
                t: [None] * chunk.counts.get(t, 0) for t in topics
            }
            for g in chunk.groups:
                for rank, t, row in zip(g.order.tolist(), g.log_time_ns.tolist(), g.rows, strict=True):
                    part[g.topic][rank] = (t, row.tobytes())
            for topic in topics:
                assert None not in part[topic]
                got[topic].extend(p for p in part[topic] if p is not None)
        assert n_chunks > 1
        assert got == expected


def _write(
    path: Path,
    ins: list[bytes],
    poses: list[bytes],
    *,
    compression: CompressionType = CompressionType.ZSTD,
    crcs: bool = True,
) -> list[tuple[str, int]]:
    """A small MCAP file of /ins/solution and /truth/pose payloads as given (several chunks, with
    message indexes); returns (topic, log time) of every message in order."""
    written = []
    with path.open("wb") as f:
        w = Writer(f, chunk_size=2048, compression=compression, enable_crcs=crcs)
        w.start(profile=lf.PROFILE, library="test")
        ids = {}
        for topic, schema in (
            (lf.TOPIC_INS_SOLUTION, lf.SCHEMA_INS_SOLUTION),
            (lf.TOPIC_TRUTH_POSE, lf.SCHEMA_POSE_STAMPED),
        ):
            sid = w.register_schema(schema, lf.SCHEMA_ENCODING, lf.MSGDEFS[schema].encode())
            ids[topic] = w.register_channel(topic, lf.MESSAGE_ENCODING, sid)
        t = T0
        for i in range(max(len(ins), len(poses))):
            for topic, payloads in ((lf.TOPIC_INS_SOLUTION, ins), (lf.TOPIC_TRUTH_POSE, poses)):
                if i < len(payloads):
                    w.add_message(ids[topic], log_time=t, data=payloads[i], publish_time=t)
                    written.append((topic, t))
                    t += 1_000_000
        w.finish()
    return written


def _ins_payloads(n: int) -> list[bytes]:
    frames = ["ins", "ins", "gnss-antenna-1", "i", "ins"]
    return [
        lf.encode_ins_solution(
            InsSolution(T0 + i * 20_000_000, 0.1 * i, -0.2, 136.0 + i, 45.5, 7.25, 300.0 + i), frames[i % 5]
        )
        for i in range(n)
    ]


def _pose_payloads(n: int) -> list[bytes]:
    rots = Rotation.random(n, random_state=3).as_matrix()
    frames = ["world", "world", "map", "w", "world"]
    # stamps not in message order, so the sort of the truth track is exercised
    return [
        lf.encode_pose_stamped(T0 + ((i * 7) % n) * 5_000_000, rots[i], [i, 2.0 * i, -0.5], frames[i % 5])
        for i in range(n)
    ]


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE])
@pytest.mark.parametrize("recover", [False, True], ids=["indexed", "recover"])
def test_mixed_frame_ids_over_many_chunks_match(
    tmp_path: Path, recover: bool, compression: CompressionType
) -> None:
    path = tmp_path / "mixed.mcap"
    _write(path, _ins_payloads(60), _pose_payloads(90), compression=compression)
    assert iter_indexed_rows(path, [lf.TOPIC_TRUTH_POSE]) is not None
    assert_same(path, recover=recover)


@pytest.mark.parametrize("recover", [False, True], ids=["indexed", "recover"])
@pytest.mark.parametrize("topic", [lf.TOPIC_INS_SOLUTION, lf.TOPIC_TRUTH_POSE])
def test_corrupted_message_in_the_middle_names_topic_log_time_and_field(
    tmp_path: Path, recover: bool, topic: str
) -> None:
    ins, poses = _ins_payloads(40), _pose_payloads(40)
    bad = 17
    if topic == lf.TOPIC_INS_SOLUTION:
        ins[bad] = ins[bad][:70]
        field = "attitude/position/velocity"
    else:
        poses[bad] = poses[bad][:40]
        field = "pose"
    path = tmp_path / "bad.mcap"
    written = _write(path, ins, poses)
    t_bad = [t for tp, t in written if tp == topic][bad]
    with pytest.raises(ReplayInputError) as exc:
        (read_ins if topic == lf.TOPIC_INS_SOLUTION else read_truth)(path, recover=recover)
    message = str(exc.value)
    assert message.startswith(f"{path}: {topic} at log time {t_bad} ns: ")
    assert f"while reading {field}" in message
    assert "of the batch" not in message  # the per-message decoder's own words
    if topic == lf.TOPIC_TRUTH_POSE:
        read_ins(path, recover=recover)  # the INS beside a bad truth message reads as ever


def test_no_ins_and_no_truth(tmp_path: Path) -> None:
    path = tmp_path / "truth-only.mcap"
    _write(path, [], _pose_payloads(5))
    with pytest.raises(NoInsError, match="no INS data"):
        read_ins(path)
    path = tmp_path / "ins-only.mcap"
    _write(path, _ins_payloads(5), [])
    samples = read_ins(path)
    assert len(samples) == 5 and samples.values.shape == (5, 6)
    assert read_truth(path) is None


@pytest.mark.parametrize(
    ("crcs", "found"), [(False, "points at offset"), (True, r"is damaged \(CRC mismatch\)")]
)
def test_index_pointing_at_no_message_is_refused_as_one_by_one(
    tmp_path: Path, crcs: bool, found: str
) -> None:
    """Without chunk CRCs the index check finds it; with them (every recorder file) the CRC does
    first. Either way the project's own error, the same from both readers."""
    ins = _ins_payloads(30)
    path = tmp_path / "bad-index.mcap"
    _write(path, ins, _pose_payloads(30), compression=CompressionType.NONE, crcs=crcs)
    raw = bytearray(path.read_bytes())
    at = raw.index(ins[11]) - 31  # the Message record's opcode (payload after a 31-byte head)
    assert raw[at] == 0x05
    raw[at] = 0x01
    path.write_bytes(bytes(raw))
    one_by_one = iter_indexed(path, [lf.TOPIC_INS_SOLUTION])
    assert one_by_one is not None
    with pytest.raises(DamagedDriveError, match=found) as expected:
        list(one_by_one)
    with pytest.raises(DamagedDriveError) as got:
        read_ins(path)
    assert str(got.value) == str(expected.value)
    assert "chunk at offset" in str(got.value) and "--recover" in str(got.value)
