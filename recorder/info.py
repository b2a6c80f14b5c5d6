"""``canopycorr info DRIVE.mcap``: what a drive holds, how regular its streams are, how it ended.

Works on files that lost their summary too (recover mode streams the records). Per stream: message
count, span, rate, and gaps (intervals longer than ``gap_factor`` times the median interval; for
sensor streams, measured on the devices' own stamps, as receive times on a network come in bursts,
with the number of messages the gaps hide). Clock offsets are measured from the data:
header/publish time (device, UTC) minus receive time.

Integrity: a file whose summary, chunks or data section fail their CRCs is reported, never called
closed cleanly. When a plain read meets a damaged chunk, the file is read again record by record
(recover mode), which skips each damaged chunk or record and lists it with its offset and the time
span lost. A recover pass that finds no message at all is an error.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from recorder import logformat as lf
from recorder.clock import vlp16_device_time_ns
from recorder.reading import DamagedDriveError, Drive, DriveMessage, DriveReadError, open_drive

_DEVICE_STAMPED = {lf.TOPIC_VELODYNE_POSITION, lf.TOPIC_INS_SOLUTION, lf.TOPIC_INS_IMU, lf.TOPIC_INS_FIX}
"""Topics whose gaps and rates are measured on device time (receive times are bursty on a network)."""


@dataclass(frozen=True)
class StreamInfo:
    """One topic of a drive: counts, span, rate, gaps and the measured clock offset."""

    topic: str
    schema: str
    messages: int
    first_ns: int
    """First and last log time (receive time) of the topic."""
    last_ns: int
    rate_hz: float
    gaps: int
    max_gap_s: float
    missing_estimate: int
    items: int
    """Packets for the LiDAR (several per message), else the message count."""
    clock_offset_s: float | None


@dataclass(frozen=True)
class DriveInfo:
    """What :func:`drive_info` found in a drive: size, clean close, streams, metadata."""

    path: Path
    size_bytes: int
    closed_cleanly: bool
    read_stopped: str
    start_ns: int
    end_ns: int
    streams: tuple[StreamInfo, ...]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    last_stats: lf.RecorderStats | None = None
    damage: tuple[str, ...] = ()
    """One line per damaged chunk or record (offset, why, time span lost), in file order."""
    data_crc_ok: bool | None = None
    """The data-section CRC check: None when the file stores none."""

    @property
    def intact(self) -> bool:
        """Summary present and nothing damaged."""
        return self.closed_cleanly and not self.damage and self.data_crc_ok is not False

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) / 1e9

    def stream(self, topic: str) -> StreamInfo:
        """The :class:`StreamInfo` of ``topic`` (KeyError naming the file when absent)."""
        for s in self.streams:
            if s.topic == topic:
                return s
        raise KeyError(f"{self.path}: no topic {topic}")


def _gaps(times: np.ndarray, gap_factor: float) -> tuple[int, float, int, float]:
    """(gap count, longest interval s, missing items estimate, rate Hz) of sorted times (ns)."""
    if times.size < 2:
        return 0, 0.0, 0, 0.0
    dt = np.diff(times).astype(np.float64)
    pos = dt[dt > 0]
    if pos.size == 0:
        return 0, 0.0, 0, 0.0
    med = float(np.median(pos))
    big = dt > gap_factor * med
    missing = int(np.sum(np.round(dt[big] / med) - 1)) if big.any() else 0
    span = float(times[-1] - times[0])
    rate = (times.size - 1) / span * 1e9 if span > 0 else 0.0
    return int(big.sum()), float(dt.max()) / 1e9, missing, rate


def _tally(
    m: DriveMessage,
    counts: dict[str, int],
    spans: dict[str, list[int]],
    times: dict[str, list[int]],
    offsets: dict[str, list[int]],
) -> lf.RecorderStats | None:
    """Count one message into the per-topic tallies; the decoded stats when it is a stats message."""
    counts[m.topic] = counts.get(m.topic, 0) + 1
    span = spans.setdefault(m.topic, [m.log_time_ns, m.log_time_ns])
    span[0] = min(span[0], m.log_time_ns)
    span[1] = max(span[1], m.log_time_ns)
    if m.topic == lf.TOPIC_VELODYNE_PACKETS:
        scan = lf.decode_velodyne_scan(m.data)
        # device times: capture/receive times of a real network are bursty
        dev = times.setdefault(m.topic, [])
        for rx, p in zip(scan.packet_stamps_ns.tolist(), scan.packets, strict=True):
            dev.append(vlp16_device_time_ns(lf.vlp16_top_of_hour_us(p), rx))
        if scan.packets:
            offsets.setdefault(m.topic, []).append(scan.stamp_ns - int(scan.packet_stamps_ns[0]))
        return None
    device_stamped = m.topic in _DEVICE_STAMPED
    times.setdefault(m.topic, []).append(m.publish_time_ns if device_stamped else m.log_time_ns)
    if m.topic in (lf.TOPIC_INS_SOLUTION, lf.TOPIC_VELODYNE_POSITION):
        offsets.setdefault(m.topic, []).append(m.publish_time_ns - m.log_time_ns)
    if m.topic == lf.TOPIC_RECORDER_STATS:
        return lf.decode_recorder_stats(m.data)
    return None


def drive_info(path: str | Path, *, gap_factor: float = 3.0, recover: bool | None = None) -> DriveInfo:
    """Read a whole drive once and summarise it (bounded memory: one int64 per packet/message)."""
    path = Path(path)
    times: dict[str, list[int]] = {}
    offsets: dict[str, list[int]] = {}
    counts: dict[str, int] = {}
    spans: dict[str, list[int]] = {}
    last_stats: lf.RecorderStats | None = None
    damage: list[str] = []
    try:
        with open_drive(path, recover=recover) as d:
            schemas, metadata, last_stats, crc_ok = _read_all(d, counts, spans, times, offsets)
    except DamagedDriveError as e:
        if recover is False:
            raise
        damage.append(f"plain read: {str(e).removeprefix(f'{path}: ')}")
        times, offsets, counts, spans = {}, {}, {}, {}
        d = open_drive(path, recover=True)
        with d:
            schemas, metadata, last_stats, crc_ok = _read_all(d, counts, spans, times, offsets)
    closed = d.has_summary
    stopped = d.report.stopped_reason if d.recover else "footer"
    if d.recover:
        damage = [x.describe() for x in d.report.damage]
        if d.summary_problem is not None:
            damage.insert(0, d.summary_problem)
        if d.report.orphans:
            damage.append(f"{d.report.orphans} messages of channels whose channel record was lost (skipped)")
        if not counts:
            raise DriveReadError(
                f"no readable messages recovered from {path} ({len(damage)} damaged stretches; "
                f"stopped: {stopped})"
            )
    streams = []
    start = end = 0
    all_first = []
    all_last = []
    for topic in sorted(counts):
        t = np.sort(np.asarray(times.get(topic, []), dtype=np.int64))
        gaps, max_gap, missing, rate = _gaps(t, gap_factor)
        off = offsets.get(topic)
        streams.append(
            StreamInfo(
                topic=topic,
                schema=schemas.get(topic, ""),
                messages=counts[topic],
                first_ns=spans[topic][0],
                last_ns=spans[topic][1],
                rate_hz=rate,
                gaps=gaps,
                max_gap_s=max_gap,
                missing_estimate=missing,
                items=int(t.size),
                clock_offset_s=float(np.median(off)) / 1e9 if off else None,
            )
        )
        all_first.append(spans[topic][0])
        all_last.append(spans[topic][1])
    if all_first:
        start, end = min(all_first), max(all_last)
    return DriveInfo(
        path,
        path.stat().st_size,
        closed,
        stopped,
        start,
        end,
        tuple(streams),
        metadata,
        last_stats,
        tuple(damage),
        crc_ok,
    )


def _read_all(
    d: Drive,
    counts: dict[str, int],
    spans: dict[str, list[int]],
    times: dict[str, list[int]],
    offsets: dict[str, list[int]],
) -> tuple[dict[str, str], dict[str, dict[str, str]], lf.RecorderStats | None, bool | None]:
    """(topics, metadata, last recorder stats, data CRC check) of one pass over every message."""
    schemas = d.topics()
    metadata = d.metadata()
    last_stats = None
    for m in d.messages():
        try:
            last_stats = _tally(m, counts, spans, times, offsets) or last_stats
        except lf.LogFormatError as e:
            raise DriveReadError(
                f"{d.path}: {m.topic} message at log time {m.log_time_ns} ns (sequence {m.sequence}): {e}"
            ) from None
    return schemas, metadata, last_stats, d.data_crc_ok()


def format_info(info: DriveInfo) -> str:
    """A human-readable report."""
    if info.intact:
        closed = "yes (summary present)"
    elif info.closed_cleanly:
        closed = "summary present, but the file is DAMAGED (below)"
    else:
        closed = f"NO, read in recover mode; stopped at: {info.read_stopped}"
    lines = [
        f"{info.path}  ({info.size_bytes / 1e6:.1f} MB)",
        f"  closed cleanly: {closed}",
        f"  duration: {info.duration_s:.3f} s",
    ]
    if info.damage or info.data_crc_ok is False:
        lines.append(f"  DAMAGED: {len(info.damage)} chunk(s)/record(s) skipped")
        lines += [f"    {line}" for line in info.damage]
        if info.data_crc_ok is False and not info.damage:  # the CRC covers the chunks too
            lines.append("    data-section CRC mismatch: bytes outside the chunks (metadata, indexes) differ")
    rec = info.metadata.get(lf.METADATA_RECORDING, {})
    if rec:
        lines.append(
            f"  log format {rec.get(lf.KEY_LOG_FORMAT_VERSION, '?')}, "
            f"software {rec.get(lf.KEY_SOFTWARE_VERSION, '?')}, "
            f"source {rec.get(lf.KEY_SOURCE, '?')}, site {rec.get(lf.KEY_SITE, '-')}"
        )
    lidar = info.metadata.get(lf.METADATA_LIDAR, {})
    if lidar:
        lines.append(
            f"  lidar model {lidar.get(lf.KEY_MODEL, '?')} ({lidar.get(lf.KEY_MODEL_SOURCE, 'given')})"
        )
    lines.append(
        f"  {'topic':<22}{'schema':<34}{'msgs':>8}{'items':>9}{'rate Hz':>10}{'gaps':>6}{'max gap s':>11}"
        f"{'missing':>9}{'offset s':>19}"
    )
    for s in info.streams:
        off = f"{s.clock_offset_s:+.6f}" if s.clock_offset_s is not None else "-"
        lines.append(
            f"  {s.topic:<22}{s.schema:<34}{s.messages:>8}{s.items:>9}{s.rate_hz:>10.2f}{s.gaps:>6}"
            f"{s.max_gap_s:>11.4f}{s.missing_estimate:>9}{off:>19}"
        )
    if info.last_stats is not None:
        st = info.last_stats
        lines.append(
            f"  last recorder stats: uptime {st.uptime_s:.1f} s, rotations {st.rotations_written}, "
            f"write errors {st.write_errors}"
        )
        for ss in st.streams:
            lines.append(
                f"    {ss.name:<12} received {ss.received} written {ss.written} malformed {ss.malformed} "
                f"dropped {ss.dropped}"
            )
    close = info.metadata.get(lf.METADATA_CLOSE)
    if close:
        offsets = json.loads(close.get(lf.KEY_CLOCK_OFFSETS, "{}"))
        for dev, o in offsets.items():
            lines.append(f"  clock offset {dev}: {o['offset_s']:+.6f} s (jitter {o['jitter_s']:.6f} s)")
        if close.get(lf.KEY_WRITE_ERRORS, "0") != "0":
            lines.append(f"  WRITE ERRORS: {close[lf.KEY_WRITE_ERRORS]} ({close.get(lf.KEY_LAST_ERROR, '')})")
    return "\n".join(lines)
