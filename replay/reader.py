"""Stream a recorded drive: LiDAR rotations with per-point times, the INS timeline, the truth track.

Memory stays bounded whatever the drive's length: rotations are read one MCAP message at a time
(the chunk index seeks to the requested time range), decoded and handed on. Only the INS stream
(about 50 rows a second) and, for simulated drives, the truth poses are held whole.

Times: every time handed to the method library is **device time** (UTC, float64 seconds), never
the host's receive time: a point's time is its packet's top-of-hour stamp resolved to UTC
(:class:`recorder.devicetime.LidarTimeBase`) plus velodyne-decoder's firing offset; an INS
sample's time is its GPS time. Log times (receive order) only select and order messages.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, TypeVar

import numpy as np
import velodyne_decoder as vd
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from canopycorr.errors import CanopycorrError
from canopycorr.frames import BODY_FRAME, LIDAR_FRAME, Transform, study_mount
from canopycorr.timeline import InsTimeline
from recorder import logformat as lf
from recorder.devicetime import LidarTimeBase, resolve_ms_of_week_array
from recorder.reading import DriveReadError, check_integrity, open_drive
from recorder.records import InsSolution
from replay.errors import ReplayError
from replay.indexed import iter_indexed, iter_indexed_rows

FloatArray = NDArray[np.float64]

VLP16_PRODUCT_ID = 0x22
HDL32E_PRODUCT_ID = 0x21
# Median packet spacing of a VLP-16 is 1327 us (664 us dual); an HDL-32E's is 553 us (276 us dual).
_VLP16_MIN_PACKET_SPACING_US = 600.0
_NS = 1_000_000_000


class ReplayInputError(ReplayError):
    """A drive that cannot be replayed as asked (no LiDAR, no INS, unknown model, bad range)."""


class NoInsError(ReplayInputError):
    """The drive holds no INS data (a LiDAR-only capture)."""


@dataclass(frozen=True, eq=False)
class Scan:
    """One decoded rotation: points in the velodyne frame and each point's firing time.

    Times are kept compact (``t0_s`` float64 + ``dt_s`` float32 offsets, 60 ns resolution over a
    rotation) so a scan is cheap to hand between processes; :meth:`times` expands them.
    """

    index: int
    stamp_ns: int
    points: NDArray[np.float32]
    t0_s: float
    dt_s: NDArray[np.float32]
    n_packets: int
    # velodyne-decoder's return intensity (0-255) and laser ring (0-15) per point, for display;
    # None where a scan was built without them (e.g. handed over shared memory).
    intensity: NDArray[np.uint8] | None = None
    ring: NDArray[np.uint8] | None = None

    def times(self, mask: NDArray[np.bool_] | None = None) -> FloatArray:
        """Firing times (UTC seconds, float64) of all points, or of the masked ones."""
        dt = self.dt_s if mask is None else self.dt_s[mask]
        return self.t0_s + dt.astype(np.float64)

    @property
    def t_s(self) -> float:
        """The scan's time: the middle firing time of its points (its log time when empty)."""
        if self.dt_s.size == 0:
            return self.stamp_ns / _NS
        return self.t0_s + float(self.dt_s[self.dt_s.size // 2])


@dataclass(frozen=True)
class TimeRange:
    """A window on the shared clock in seconds relative to the first LiDAR message."""

    start_s: float | None = None
    end_s: float | None = None

    def __post_init__(self) -> None:
        if self.start_s is not None and self.start_s < 0:
            raise ReplayInputError(f"--start must be >= 0 s, got {self.start_s}")
        if self.start_s is not None and self.end_s is not None and self.end_s <= self.start_s:
            raise ReplayInputError(f"--end ({self.end_s} s) must be after --start ({self.start_s} s)")


@dataclass(frozen=True)
class TruthTrack:
    """The simulator's true base_link poses in the world (``/truth/pose``), sorted by time."""

    t_s: FloatArray
    rotation: FloatArray
    translation: FloatArray


@dataclass(frozen=True)
class DriveInfo:
    """What the replay needs from the metadata records."""

    metadata: dict[str, dict[str, str]]
    mount: Transform
    lidar_model: str | None
    site: str | None
    nozzle_distances_m: tuple[float, ...] | None
    simulated: bool
    damage: tuple[str, ...] = ()
    """Damaged chunks and records a recover-mode read skips (offset, why, time span lost)."""


class RawMessage(NamedTuple):
    """A stored message: topic, MCAP log time (ns, the shared host clock), CDR payload."""

    topic: str
    log_time_ns: int
    data: bytes


def iter_messages(
    path: str | Path,
    topics: list[str],
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    recover: bool = False,
) -> Iterator[RawMessage]:
    """Messages of ``topics`` with ``start_ns <= log_time < end_ns``, with bounded memory.

    A cleanly closed file is read through its message indexes (:mod:`replay.indexed`; chunk by
    chunk, which for each topic of a recorder-written file is log-time order); otherwise through
    the recorder's reader. A file without summary needs ``recover`` (it is refused otherwise,
    naming the file).
    """
    fast = None if recover else iter_indexed(path, topics)
    if fast is not None:
        for topic, t, data in fast:
            if (start_ns is None or t >= start_ns) and (end_ns is None or t < end_ns):
                yield RawMessage(topic, t, data)
        return
    with open_drive(path, recover=recover) as drive:
        for m in drive.messages(topics, start_ns=start_ns, end_ns=end_ns):
            yield RawMessage(m.topic, m.log_time_ns, m.data)


def read_drive_info(path: str | Path, *, recover: bool = False) -> DriveInfo:
    """Metadata of the drive: mount extrinsic, LiDAR model, site, distances, whether simulated,
    and its damage (:func:`recorder.reading.check_integrity`: plain mode refuses a file whose
    data-section CRC fails, recover mode lists what it will skip)."""
    damage = check_integrity(path, recover=recover)
    with open_drive(path, recover=recover) as drive:
        meta = drive.metadata()
    mount_rec = meta.get(lf.METADATA_MOUNT, {})
    mount = study_mount()
    if lf.KEY_BASE_LINK_T_VELODYNE in mount_rec:
        try:
            m = np.asarray(json.loads(mount_rec[lf.KEY_BASE_LINK_T_VELODYNE]), dtype=np.float64).reshape(4, 4)
            mount = Transform(BODY_FRAME, LIDAR_FRAME, m[:3, :3], m[:3, 3])
        except (ValueError, TypeError) as exc:
            raise ReplayInputError(
                f"{path}: metadata {lf.METADATA_MOUNT}.{lf.KEY_BASE_LINK_T_VELODYNE} is not a 4x4 rigid "
                f"transform ({exc})"
            ) from exc
    distances: tuple[float, ...] | None = None
    if lf.KEY_NOZZLE_DISTANCES_M in mount_rec:
        try:
            distances = tuple(float(d) for d in json.loads(mount_rec[lf.KEY_NOZZLE_DISTANCES_M]))
        except (ValueError, TypeError) as exc:
            raise ReplayInputError(f"{path}: metadata nozzle_distances_m is not a list of numbers") from exc
    model = meta.get(lf.METADATA_LIDAR, {}).get(lf.KEY_MODEL) or None
    site = meta.get(lf.METADATA_RECORDING, {}).get(lf.KEY_SITE) or None
    simulated = lf.METADATA_TRUTH in meta or lf.METADATA_SIMULATION in meta
    return DriveInfo(meta, mount, model, site, distances, simulated, damage)


def is_decoder_model(name: str) -> bool:
    """Whether velodyne-decoder knows a model of this name (e.g. ``VLP16``)."""
    try:
        _model_from_name(name)
    except ReplayInputError:
        return False
    return True


def _model_from_name(name: str) -> vd.Model:
    key = name.replace("-", "").replace("_", "").upper()
    for member_name, member in vd.Model.__members__.items():
        if member_name.upper() == key:
            return member
    raise ReplayInputError(f"unknown LiDAR model {name!r}; choose from {', '.join(vd.Model.__members__)}")


@dataclass(frozen=True)
class ModelChoice:
    """The decoder model and whether the packets' product id byte must be rewritten for it."""

    model: vd.Model | None
    patch_product_id: int | None


def choose_model(packets: list[bytes], override: str | None) -> ModelChoice:
    """Decoder model for these packets.

    With ``override`` (e.g. ``VLP16``) the model is forced and, for a VLP-16, packets of early
    firmware that write the HDL-32E's product id 0x21 are relabelled so the decoder never refuses
    them. Without it, product id 0x21 with VLP-16 packet spacing (> 600 us) is read as a VLP-16;
    every other id is left to velodyne-decoder's own detection.
    """
    if override is not None:
        model = _model_from_name(override)
        patch = VLP16_PRODUCT_ID if model == vd.Model.VLP16 else None
        return ModelChoice(model, patch)
    if not packets:
        return ModelChoice(None, None)
    if packets[0][1205] == HDL32E_PRODUCT_ID and len(packets) >= 2:
        toh = np.array([lf.vlp16_top_of_hour_us(p) for p in packets[:64]], dtype=np.int64)
        spacing = np.diff(toh)
        spacing = spacing[(spacing > 0) & (spacing < 100_000)]
        if spacing.size and float(np.median(spacing)) > _VLP16_MIN_PACKET_SPACING_US:
            return ModelChoice(vd.Model.VLP16, VLP16_PRODUCT_ID)
    return ModelChoice(None, None)


class LidarDecoder:
    """velodyne-decoder's StreamDecoder fed one rotation message at a time (packets as ``bytes``)."""

    def __init__(self, model_override: str | None = None, time_base: LidarTimeBase | None = None) -> None:
        self._override = model_override
        self._time_base = time_base
        self._decoder: vd.StreamDecoder | None = None
        self._patch: int | None = None
        self.model: vd.Model | None = None

    def _start(self, packets: list[bytes]) -> vd.StreamDecoder:
        choice = choose_model(packets, self._override)
        config = vd.Config()
        if choice.model is not None:
            config.model = choice.model
        self._patch = choice.patch_product_id
        self.model = choice.model
        return vd.StreamDecoder(config)

    def decode(self, index: int, msg: lf.VelodyneScanMsg, log_time_ns: int) -> Scan:
        """All points of the message's packets (finish() per message: one scan per rotation)."""
        if self._decoder is None:
            self._decoder = self._start(msg.packets)
        decoder = self._decoder
        patch = self._patch
        pieces: list[tuple[float, np.ndarray]] = []
        if self._time_base is None:
            stamps = msg.packet_stamps_ns / _NS
        else:
            toh = np.array([lf.vlp16_top_of_hour_us(p) for p in msg.packets], dtype=np.int64)
            stamps = self._time_base.resolve(toh, msg.packet_stamps_ns) / _NS
        try:
            for stamp, packet in zip(stamps.tolist(), msg.packets, strict=True):
                data = packet if patch is None or packet[1205] == patch else packet[:1205] + bytes((patch,))
                out = decoder.decode(stamp, data)
                if out is not None:
                    pieces.append((out[0].host, out[1]))
            out = decoder.finish()
        except RuntimeError as exc:
            raise ReplayInputError(
                f"LiDAR message {index} (log time {log_time_ns} ns): velodyne-decoder refused it ({exc}); "
                "pass --model to override the sensor model"
            ) from exc
        if out is not None:
            pieces.append((out[0].host, out[1]))
        return _scan_from_pieces(index, log_time_ns, pieces, len(msg.packets))


def _scan_from_pieces(
    index: int, stamp_ns: int, pieces: list[tuple[float, np.ndarray]], n_packets: int
) -> Scan:
    if not pieces:
        return Scan(index, stamp_ns, np.zeros((0, 3), np.float32), stamp_ns / _NS, np.zeros(0, np.float32), 0)
    t0 = pieces[0][0]
    if len(pieces) == 1:
        cloud = pieces[0][1]
        dt = cloud[:, 4]
    else:
        cloud = np.concatenate([arr for _, arr in pieces])
        dt = np.concatenate([(arr[:, 4] + np.float32(host - t0)) for host, arr in pieces])
    return Scan(
        index=index,
        stamp_ns=stamp_ns,
        points=np.ascontiguousarray(cloud[:, :3]),
        t0_s=float(t0),
        dt_s=np.ascontiguousarray(dt, dtype=np.float32),
        n_packets=n_packets,
        # velodyne-decoder's columns: x, y, z, intensity, time, column, ring, return type
        intensity=np.clip(cloud[:, 3], 0, 255).astype(np.uint8),
        ring=cloud[:, 6].astype(np.uint8),
    )


def lidar_time_bounds(path: str | Path, *, recover: bool = False) -> tuple[int, int]:
    """Log times (ns) of the first and last LiDAR message."""
    first = last = None
    for msg in iter_messages(path, [lf.TOPIC_VELODYNE_PACKETS], recover=recover):
        if first is None:
            first = msg.log_time_ns
        last = msg.log_time_ns
    if first is None or last is None:
        raise ReplayInputError(f"{path}: no LiDAR messages on {lf.TOPIC_VELODYNE_PACKETS}")
    return first, last


def window_ns(path: str | Path, window: TimeRange, *, recover: bool = False) -> tuple[int | None, int | None]:
    """The absolute log-time window [start, end) of a relative time range."""
    if window.start_s is None and window.end_s is None:
        return None, None
    first = next(iter_messages(path, [lf.TOPIC_VELODYNE_PACKETS], recover=recover), None)
    if first is None:
        raise ReplayInputError(f"{path}: no LiDAR messages on {lf.TOPIC_VELODYNE_PACKETS}")
    t0 = first.log_time_ns
    start = None if window.start_s is None else t0 + round(window.start_s * _NS)
    end = None if window.end_s is None else t0 + round(window.end_s * _NS)
    return start, end


def iter_scans(
    path: str | Path,
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    recover: bool = False,
    model: str | None = None,
    first_index: int = 0,
    time_base: LidarTimeBase | None = None,
) -> Iterator[Scan]:
    """Decoded rotations in log-time order; ``index`` counts messages from ``first_index``.

    With ``time_base`` the points carry device time (UTC); without, receive time.
    """
    decoder = LidarDecoder(model, time_base)
    index = first_index
    for raw in iter_messages(
        path, [lf.TOPIC_VELODYNE_PACKETS], start_ns=start_ns, end_ns=end_ns, recover=recover
    ):
        try:
            msg = lf.decode_velodyne_scan(raw.data)
        except lf.LogFormatError as exc:
            raise ReplayInputError(f"{path}: LiDAR message at log time {raw.log_time_ns} ns: {exc}") from exc
        yield decoder.decode(index, msg, raw.log_time_ns)
        index += 1


def _solutions_from_raw(
    path: str | Path, recover: bool, reference: LidarTimeBase | None = None
) -> tuple[list[int], list[InsSolution]]:
    """Re-decode ``/ins/raw`` with the recorder's protocol parsers: (receive times, solutions).

    ``reference`` (a GPS-locked LiDAR) gives the week of a bare ms-of-week, else the receive time.
    """
    from recorder.protocols import inertiallabs, nmea

    parsers: dict[str, object] = {}
    times: list[int] = []
    sols: list[InsSolution] = []
    for raw in iter_messages(path, [lf.TOPIC_INS_RAW], recover=recover):
        try:
            pkt = lf.decode_raw_packet(raw.data)
        except lf.LogFormatError as exc:
            raise ReplayInputError(
                f"{path}: /ins/raw message at log time {raw.log_time_ns} ns: {exc}"
            ) from exc
        parser = parsers.get(pkt.protocol)
        if parser is None:
            if pkt.protocol == lf.PROTOCOL_INERTIALLABS:
                parser = inertiallabs.FrameParser()
            elif pkt.protocol == lf.PROTOCOL_NMEA:
                parser = nmea.NmeaParser()
            else:
                raise ReplayInputError(
                    f"{path}: /ins/raw protocol {pkt.protocol!r} is not one of {lf.INS_PROTOCOLS}"
                )
            parsers[pkt.protocol] = parser
        ref = (
            raw.log_time_ns
            if reference is None
            else int(reference.reference_ns(np.array([raw.log_time_ns]))[0])
        )
        for _frame, sol in parser.feed(pkt.data, reference_ns=ref):  # type: ignore[attr-defined]
            times.append(raw.log_time_ns)
            sols.append(sol)
    return times, sols


@dataclass(frozen=True, eq=False)
class InsSamples:
    """INS samples as arrays: device times (UTC ns), (roll, pitch, yaw, lat, lon, alt) rows, and
    the host receive times (ns) they arrived at."""

    t_ns: NDArray[np.int64]
    values: FloatArray
    source: str
    receive_ns: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.t_ns.size)


def _attitude_position(sol: InsSolution) -> tuple[float, ...]:
    return (sol.roll_deg, sol.pitch_deg, sol.yaw_deg, sol.latitude_deg, sol.longitude_deg, sol.altitude_m)


def read_ins(
    path: str | Path, *, recover: bool = False, reference: LidarTimeBase | None = None
) -> InsSamples:
    """The INS samples on device time, from ``/ins/solution`` or else re-decoded from ``/ins/raw``.

    A GPS-locked LiDAR (``reference``) gives the GPS week of a bare ms-of-week stamp, so the host
    clock never decides it; otherwise the stored device time stands (week nearest the receive time).

    The payloads are gathered as byte rows and decoded many at once
    (:func:`recorder.logformat.decode_ins_solution_rows`), bit-identical to decoding them one by
    one; values go straight into flat arrays (48 bytes a sample), not objects.
    """
    ins = _gather(path, [lf.TOPIC_INS_SOLUTION], recover)[lf.TOPIC_INS_SOLUTION]
    cols = _decode_topic(
        path,
        ins,
        lf.decode_ins_solution_rows,
        lambda a: {"values": a.values, "device": a.device_time_ns, "ms": a.gps_ms_of_week},
    )
    values, receive = cols["values"], ins.log_time_ns
    times = cols["device"].astype(np.int64)
    if reference is not None and reference.locked and times.size:
        ms = cols["ms"].astype(np.int64)
        has_ms = ms >= 0
        reresolved = resolve_ms_of_week_array(np.where(has_ms, ms, 0), reference.reference_ns(receive))
        times = np.where(has_ms, reresolved, times)
    source = lf.TOPIC_INS_SOLUTION
    if not times.size:
        raw_times, sols = _solutions_from_raw(path, recover, reference)
        receive = np.asarray(raw_times, dtype=np.int64)
        times = np.asarray([sol.device_time_ns for sol in sols], dtype=np.int64)
        values = np.array([_attitude_position(sol) for sol in sols], dtype=np.float64).reshape(-1, 6)
        source = lf.TOPIC_INS_RAW
    if not times.size:
        raise NoInsError(
            f"{path}: no INS data (neither {lf.TOPIC_INS_SOLUTION} nor {lf.TOPIC_INS_RAW}); "
            "the correction needs the vehicle's attitude"
        )
    return InsSamples(times, values, source, receive)


@dataclass(frozen=True, eq=False)
class _Gathered:
    """One topic's payloads in read order: log times, and byte rows grouped by payload length
    (``groups[L] = (positions in read order, rows (n, L))``)."""

    topic: str
    log_time_ns: NDArray[np.int64]
    groups: dict[int, tuple[NDArray[np.int64], NDArray[np.uint8]]]


def _gather(path: str | Path, topics: list[str], recover: bool) -> dict[str, _Gathered]:
    """Every payload of ``topics`` as byte rows: through the message indexes (no Python object per
    message) when the file has them, else message by message through :func:`iter_messages`."""
    chunks = None if recover else iter_indexed_rows(path, topics)
    if chunks is None:
        return _gather_messages(path, topics, recover)
    base = dict.fromkeys(topics, 0)
    parts: dict[str, dict[int, list[tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.uint8]]]]]
    parts = {t: {} for t in topics}
    for chunk in chunks:
        for g in chunk.groups:
            parts[g.topic].setdefault(g.rows.shape[1], []).append(
                (base[g.topic] + g.order, g.log_time_ns, g.rows)
            )
        for topic, n in chunk.counts.items():
            base[topic] += n
    out = {}
    for topic in topics:
        times = np.zeros(base[topic], dtype=np.int64)
        groups = {}
        for length, pieces in parts[topic].items():
            pos = np.concatenate([p for p, _, _ in pieces])
            times[pos] = np.concatenate([t for _, t, _ in pieces])
            groups[length] = (pos, np.concatenate([r for _, _, r in pieces]))
        out[topic] = _Gathered(topic, times, groups)
    return out


def _gather_messages(path: str | Path, topics: list[str], recover: bool) -> dict[str, _Gathered]:
    times: dict[str, list[int]] = {t: [] for t in topics}
    payloads: dict[str, list[bytes]] = {t: [] for t in topics}
    for raw in iter_messages(path, topics, recover=recover):
        times[raw.topic].append(raw.log_time_ns)
        payloads[raw.topic].append(raw.data)
    out = {}
    for topic in topics:
        by_length: dict[int, list[int]] = {}
        for i, data in enumerate(payloads[topic]):
            by_length.setdefault(len(data), []).append(i)
        groups = {}
        for length, idx in by_length.items():
            joined = b"".join(payloads[topic][i] for i in idx)
            rows = np.frombuffer(joined, dtype=np.uint8).reshape(len(idx), length)
            groups[length] = (np.asarray(idx, dtype=np.int64), rows)
        out[topic] = _Gathered(topic, np.asarray(times[topic], dtype=np.int64), groups)
    return out


_Decoded = TypeVar("_Decoded")


def _decode_topic(
    path: str | Path,
    gathered: _Gathered,
    decode_rows: Callable[[NDArray[np.uint8]], _Decoded],
    columns: Callable[[_Decoded], dict[str, np.ndarray]],
) -> dict[str, np.ndarray]:
    """The topic's columns in read order, each length group decoded at once.

    A message that does not decode is a :class:`ReplayInputError` naming the topic and its log
    time (the first such message in read order).
    """
    out: dict[str, np.ndarray] = {}
    failure: tuple[int, int, lf.LogFormatError] | None = None
    n = gathered.log_time_ns.size
    for pos, rows in gathered.groups.values():
        try:
            cols = columns(decode_rows(rows))
        except lf.BatchDecodeError as exc:
            where = int(pos[exc.index])
            if failure is None or where < failure[0]:
                failure = (where, int(gathered.log_time_ns[where]), exc.error)
            continue
        for key, v in cols.items():
            if key not in out:
                out[key] = np.zeros((n, *v.shape[1:]), dtype=v.dtype)
            out[key][pos] = v
    if failure is not None:
        _, t, err = failure
        raise ReplayInputError(f"{path}: {gathered.topic} at log time {t} ns: {err}") from err
    if not out:  # no messages: empty columns of the right shapes
        cols = columns(decode_rows(np.zeros((0, 0), dtype=np.uint8)))
        out = {key: v[:0] for key, v in cols.items()}
    return out


#: Odometer deadband (m): INS positions are quantised to about 1 cm (Inertial Labs OPVT: 1e-7 deg,
#: 1 cm altitude), which at 50 Hz and 4.5 km/h (2.5 cm steps) inflates the raw 3D arc length by
#: about 3 %; counting only moves of 20 cm or more brings it within about 0.3 % of the true track.
ODOMETER_STEP_M = 0.2


def build_timeline(
    samples: InsSamples,
    *,
    max_gap_s: float = 0.2,
    min_step_m: float = ODOMETER_STEP_M,
) -> InsTimeline:
    """The canopycorr INS timeline on device time; repeated device times are dropped."""
    order = np.argsort(samples.t_ns, kind="stable")
    t = samples.t_ns[order]
    keep = np.concatenate([[True], np.diff(t) > 0])
    v = samples.values[order[keep]]
    att, geo = v[:, :3], v[:, 3:]
    try:
        return InsTimeline.from_geodetic(
            t[keep] / _NS,
            att[:, 0],
            att[:, 1],
            att[:, 2],
            geo[:, 0],
            geo[:, 1],
            geo[:, 2],
            max_gap_s=max_gap_s,
            min_step_m=min_step_m,
        )
    except CanopycorrError as exc:
        raise ReplayInputError(f"INS timeline ({samples.source}): {exc}") from exc


#: Truth poses decoded at a time when the file has no message indexes (5 s at 200 Hz).
TRUTH_BATCH = 1000


def iter_truth(path: str | Path, *, recover: bool = False) -> Iterator[lf.PoseArrays]:
    """The truth poses (``/truth/pose``) in file order, a batch at a time: a chunk's worth through
    the message indexes (decoded as byte rows), else ``TRUTH_BATCH`` messages read one by one.

    A message that does not decode is a :class:`ReplayInputError` naming the topic and its log
    time.
    """
    chunks = None if recover else iter_indexed_rows(path, [lf.TOPIC_TRUTH_POSE])
    if chunks is None:
        yield from _iter_truth_messages(path, recover)
        return
    for chunk in chunks:
        parts = [(g, _decode_poses(path, g.log_time_ns, g.rows)) for g in chunk.groups]
        if not parts:
            continue
        order = np.argsort(np.concatenate([g.order for g, _ in parts]), kind="stable")
        yield lf.PoseArrays(
            np.concatenate([a.stamp_ns for _, a in parts])[order],
            np.concatenate([a.translation for _, a in parts])[order],
            np.concatenate([a.quaternion_xyzw for _, a in parts])[order],
        )


def _iter_truth_messages(path: str | Path, recover: bool) -> Iterator[lf.PoseArrays]:
    payloads: list[bytes] = []
    times: list[int] = []
    for m in iter_messages(path, [lf.TOPIC_TRUTH_POSE], recover=recover):
        payloads.append(m.data)
        times.append(m.log_time_ns)
        if len(payloads) >= TRUTH_BATCH:
            yield _decode_poses(path, times, payloads)
            payloads, times = [], []
    if payloads:
        yield _decode_poses(path, times, payloads)


def _decode_poses(
    path: str | Path, log_times: Sequence[int] | NDArray[np.int64], rows: NDArray[np.uint8] | list[bytes]
) -> lf.PoseArrays:
    """Equal-length byte rows or any payloads, decoded at once; a bad one named by its log time."""
    try:
        poses = (
            lf.decode_pose_stamped_batch(rows)
            if isinstance(rows, list)
            else lf.decode_pose_stamped_rows(rows)
        )
    except lf.BatchDecodeError as exc:
        t = int(log_times[exc.index])
        raise ReplayInputError(f"{path}: {lf.TOPIC_TRUTH_POSE} at log time {t} ns: {exc.error}") from exc
    # checked here, before scipy sees them: a zero or non-finite quaternion is no rotation
    q = poses.quaternion_xyzw
    norm = np.linalg.norm(q, axis=1) if q.size else np.zeros(0)
    bad = ~(np.isfinite(q).all(axis=1) & (np.abs(norm - 1.0) <= 1e-3)) | ~np.isfinite(poses.translation).all(
        axis=1
    )
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ReplayInputError(
            f"{path}: {lf.TOPIC_TRUTH_POSE} at log time {int(log_times[i])} ns: pose.orientation "
            f"{q[i].tolist()} is not a unit quaternion (norm {norm[i]:.6g}) or pose.position "
            f"{poses.translation[i].tolist()} is not finite"
        )
    return poses


def read_truth(path: str | Path, *, recover: bool = False) -> TruthTrack | None:
    """True base_link poses from ``/truth/pose`` (simulated drives), sorted by header stamp
    (stable), or None when absent."""
    batches = list(iter_truth(path, recover=recover))
    if not batches:
        return None
    t = np.concatenate([b.stamp_ns for b in batches])
    order = np.argsort(t, kind="stable")
    q = np.concatenate([b.quaternion_xyzw for b in batches])[order]
    rot = Rotation.from_quat(q).as_matrix()  # all at once, not one per message
    return TruthTrack(t[order] / _NS, rot, np.concatenate([b.translation for b in batches])[order])


__all__ = [
    "DriveInfo",
    "DriveReadError",
    "InsSamples",
    "LidarDecoder",
    "ReplayInputError",
    "Scan",
    "TimeRange",
    "TruthTrack",
    "build_timeline",
    "choose_model",
    "iter_scans",
    "iter_truth",
    "read_drive_info",
    "read_ins",
    "read_truth",
    "window_ns",
]


def lidar_message_count(path: str | Path, *, recover: bool = False) -> int | None:
    """Rotations in the file from the summary (None when unknown: recover mode, no summary).

    It opens the drive, so a file that cannot be read fails here with its :class:`DriveReadError`.
    """
    with open_drive(path, recover=True if recover else None) as drive:
        if drive.recover:
            return None
        return drive.message_counts().get(lf.TOPIC_VELODYNE_PACKETS, 0)
