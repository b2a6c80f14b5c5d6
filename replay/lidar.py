"""LiDAR rotations from a drive: the decoder model, velodyne-decoder fed one rotation at a time,
points with per-point device times, and the log-time window of a replay.

Times: a point's time is its packet's top-of-hour stamp resolved to UTC
(:class:`recorder.devicetime.LidarTimeBase`) plus velodyne-decoder's firing offset, never the
host's receive time; log times (receive order) only select and order messages.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import velodyne_decoder as vd
from numpy.typing import NDArray

from recorder import logformat as lf
from recorder.devicetime import LidarTimeBase
from replay.errors import ReplayInputError
from replay.messages import DriveLike, drive_file

FloatArray = NDArray[np.float64]

VLP16_PRODUCT_ID = 0x22
HDL32E_PRODUCT_ID = 0x21
# Median packet spacing of a VLP-16 is 1327 us (664 us dual); an HDL-32E's is 553 us (276 us dual).
_VLP16_MIN_PACKET_SPACING_US = 600.0
_NS = 1_000_000_000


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

    @property
    def time_base(self) -> LidarTimeBase | None:
        """How packet stamps become device time (None: receive time); a live stream updates it."""
        return self._time_base

    @time_base.setter
    def time_base(self, base: LidarTimeBase | None) -> None:
        self._time_base = base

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


def lidar_time_bounds(drive: DriveLike, *, recover: bool = False) -> tuple[int, int]:
    """Log times (ns) of the first and last LiDAR message."""
    first = last = None
    f = drive_file(drive, recover)
    path = f.path
    for msg in f.messages([lf.TOPIC_VELODYNE_PACKETS]):
        if first is None:
            first = msg.log_time_ns
        last = msg.log_time_ns
    if first is None or last is None:
        raise ReplayInputError(f"{path}: no LiDAR messages on {lf.TOPIC_VELODYNE_PACKETS}")
    return first, last


def window_ns(drive: DriveLike, window: TimeRange, *, recover: bool = False) -> tuple[int | None, int | None]:
    """The absolute log-time window [start, end) of a relative time range."""
    if window.start_s is None and window.end_s is None:
        return None, None
    f = drive_file(drive, recover)
    path = f.path
    first = next(iter(f.messages([lf.TOPIC_VELODYNE_PACKETS])), None)
    if first is None:
        raise ReplayInputError(f"{path}: no LiDAR messages on {lf.TOPIC_VELODYNE_PACKETS}")
    t0 = first.log_time_ns
    start = None if window.start_s is None else t0 + round(window.start_s * _NS)
    end = None if window.end_s is None else t0 + round(window.end_s * _NS)
    return start, end


def iter_scans(
    drive: DriveLike,
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    recover: bool = False,
    model: str | None = None,
    first_index: int = 0,
    time_base: LidarTimeBase | None = None,
) -> Iterator[Scan]:
    """Decoded rotations in log-time order; ``index`` counts messages from ``first_index``.

    With ``time_base`` the points carry device time (UTC); without, receive time. ``recover``
    is used only when ``drive`` is a path.
    """
    f = drive_file(drive, recover)
    path = f.path
    decoder = LidarDecoder(model, time_base)
    index = first_index
    for raw in f.messages([lf.TOPIC_VELODYNE_PACKETS], start_ns=start_ns, end_ns=end_ns):
        try:
            msg = lf.decode_velodyne_scan(raw.data)
        except lf.LogFormatError as exc:
            raise ReplayInputError(f"{path}: LiDAR message at log time {raw.log_time_ns} ns: {exc}") from exc
        yield decoder.decode(index, msg, raw.log_time_ns)
        index += 1
