"""``canopycorr info DRIVE.mcap``: what a drive holds, how regular its streams are, how it ended.

Works on files that lost their summary too (recover mode streams the records). Per stream: message
count, first and last host (receive) time and, for sensor streams, first and last device time;
rate and gaps (intervals longer than ``gap_factor`` times the median interval, with the number of
messages the gaps hide) are measured on the devices' own stamps, as receive times on a busy host
come in bursts; raw byte chunks (``/ins/raw``) have no cadence of their own and get no gap count.
Per device: the clock's lock state, how its stamps were resolved (``recorder.devicetime``) and the
offset device minus host, from the fastest deliveries (receive delays only ever add). A warning
line names devices that disagree and clocks that jump.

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
from recorder.devicetime import (
    METHOD_GPRMC,
    AnchorCollector,
    LidarTimeBase,
    iso_utc,
    lower_envelope_offset,
    position_device_time,
    resolve_ms_of_week_array,
)
from recorder.fieldstatus import warning_summary
from recorder.reading import DamagedDriveError, Drive, DriveMessage, DriveReadError, open_drive

_DEVICE_STAMPED = {lf.TOPIC_VELODYNE_POSITION, lf.TOPIC_INS_SOLUTION, lf.TOPIC_INS_IMU, lf.TOPIC_INS_FIX}
"""Topics whose gaps and rates are measured on device time (receive times are bursty on a network)."""
DISAGREE_S = 1.0
"""Two GPS-timed devices whose offsets to the host differ by more than this are warned about."""
JUMP_S = 2.0
"""A device clock that steps by more than this against the host between two messages has jumped."""
_NS = 1_000_000_000


@dataclass(frozen=True)
class DeviceClock:
    """One device's clock as the drive shows it: lock state, resolution and offset to the host."""

    device: str
    state: str
    method: str
    samples: int
    offset_s: float
    """Device minus host from the fastest delivery (the upper envelope of device - receive)."""
    delivery_spread_s: float
    """How much later than the fastest the fastest 5 % were delivered (host scheduling, not the sensor)."""
    first_ns: int
    last_ns: int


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
    """Device minus host (s) from the fastest delivery; None without device time."""
    device_first_ns: int | None = None
    """First and last device time (UTC) of the topic; None without device time."""
    device_last_ns: int | None = None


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
    clocks: tuple[DeviceClock, ...] = ()
    warnings: tuple[str, ...] = ()
    damage: tuple[str, ...] = ()
    """One line per damaged chunk or record (offset, why, time span lost), in file order."""
    data_crc_ok: bool | None = None
    """The data-section CRC check: None when the file stores none."""
    status_warnings: tuple[str, ...] = ()
    """The live recording's warnings (``/recorder/status``): each once, with the seconds it lasted."""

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


@dataclass
class _Tally:
    """Per-topic counts and times gathered in one pass (two int64 per packet or message)."""

    counts: dict[str, int] = field(default_factory=dict)
    spans: dict[str, list[int]] = field(default_factory=dict)
    device: dict[str, list[int]] = field(default_factory=dict)
    receive: dict[str, list[int]] = field(default_factory=dict)
    lidar_toh: list[int] = field(default_factory=list)
    lidar_rx: list[int] = field(default_factory=list)
    anchors: AnchorCollector = field(default_factory=AnchorCollector)
    ins_ms: list[int] = field(default_factory=list)
    status_warnings: list[tuple[str, ...]] = field(default_factory=list)

    def add(self, m: DriveMessage) -> lf.RecorderStats | None:
        """Count one message in; the decoded stats when it is a stats message."""
        self.counts[m.topic] = self.counts.get(m.topic, 0) + 1
        span = self.spans.setdefault(m.topic, [m.log_time_ns, m.log_time_ns])
        span[0] = min(span[0], m.log_time_ns)
        span[1] = max(span[1], m.log_time_ns)
        if m.topic == lf.TOPIC_VELODYNE_PACKETS:
            scan = lf.decode_velodyne_scan(m.data)
            self.lidar_toh.extend(lf.vlp16_top_of_hour_us(p) for p in scan.packets)
            self.lidar_rx.extend(scan.packet_stamps_ns.tolist())
            return None
        if m.topic == lf.TOPIC_VELODYNE_POSITION:
            raw = lf.decode_raw_packet(m.data)
            _state, utc = position_device_time(raw.data)
            self.anchors.add(raw.receive_ns, raw.data)
        if m.topic == lf.TOPIC_INS_SOLUTION:
            self.ins_ms.append(lf.decode_ins_solution(m.data).gps_ms_of_week)
        if m.topic in _DEVICE_STAMPED:
            dev = utc if m.topic == lf.TOPIC_VELODYNE_POSITION and utc is not None else m.publish_time_ns
            self.device.setdefault(m.topic, []).append(dev)
            self.receive.setdefault(m.topic, []).append(m.log_time_ns)
        else:
            self.receive.setdefault(m.topic, []).append(m.log_time_ns)
        if m.topic == lf.TOPIC_RECORDER_STATUS:
            self.status_warnings.append(lf.decode_recorder_status(m.data).warnings)
        if m.topic == lf.TOPIC_RECORDER_STATS:
            return lf.decode_recorder_stats(m.data)
        return None

    def warning_lines(self) -> tuple[str, ...]:
        """Each status warning as first said, with the seconds it was said."""
        return warning_summary(self.status_warnings)

    def lidar_base(self) -> LidarTimeBase:
        """GPS anchors when the position packets carry them, else the stamps near the receive time."""
        return self.anchors.base()

    def device_times(self) -> None:
        """Resolve the LiDAR packets' device times, and the INS's GPS week from the LiDAR's date."""
        base = self.lidar_base()
        if base.locked and self.ins_ms:
            rx = np.asarray(self.receive[lf.TOPIC_INS_SOLUTION], dtype=np.int64)
            ms = np.asarray(self.ins_ms, dtype=np.int64)
            weeks = resolve_ms_of_week_array(np.where(ms >= 0, ms, 0), base.reference_ns(rx))
            dev = np.where(ms >= 0, weeks, np.asarray(self.device[lf.TOPIC_INS_SOLUTION], dtype=np.int64))
            for topic in (lf.TOPIC_INS_SOLUTION, lf.TOPIC_INS_IMU, lf.TOPIC_INS_FIX):
                if len(self.device.get(topic, [])) == dev.size:
                    self.device[topic] = dev.tolist()
        if self.lidar_rx:
            rx = np.asarray(self.lidar_rx, dtype=np.int64)
            self.device[lf.TOPIC_VELODYNE_PACKETS] = base.resolve(np.asarray(self.lidar_toh), rx).tolist()
            self.receive[lf.TOPIC_VELODYNE_PACKETS] = self.lidar_rx


def _clock(name: str, state: str, method: str, dev: np.ndarray, rx: np.ndarray) -> DeviceClock:
    neg, spread = lower_envelope_offset(rx, dev)
    return DeviceClock(name, state, method, int(dev.size), -neg / _NS, spread, int(dev.min()), int(dev.max()))


def _clocks(tally: _Tally, metadata: dict[str, dict[str, str]]) -> tuple[list[DeviceClock], list[str]]:
    """The devices' clocks and the warnings about them (disagreeing devices, jumps)."""
    clocks: list[DeviceClock] = []
    warnings: list[str] = []
    lidar_dev = tally.device.get(lf.TOPIC_VELODYNE_PACKETS)
    if lidar_dev:
        anchors = tally.anchors.anchors()
        locked = anchors.locked
        states = ", ".join(anchors.pps_states) or "no position packets"
        base = tally.lidar_base()
        clocks.append(
            _clock(
                "vlp16",
                f"PPS {states}" + ("" if locked else " (free-running: no GPS hour or date)"),
                base.method,
                np.asarray(lidar_dev, dtype=np.int64),
                np.asarray(tally.lidar_rx, dtype=np.int64),
            )
        )
    ins_dev = tally.device.get(lf.TOPIC_INS_SOLUTION)
    if ins_dev:
        protocol = metadata.get(lf.METADATA_INS, {}).get("protocol", "?")
        clocks.append(
            _clock(
                "ins",
                "GPS time",
                f"{protocol}: GPS week and ms of week minus leap seconds (date and time for NMEA)",
                np.asarray(ins_dev, dtype=np.int64),
                np.asarray(tally.receive[lf.TOPIC_INS_SOLUTION], dtype=np.int64),
            )
        )
    gps = [c for c in clocks if c.device == "ins" or c.method == METHOD_GPRMC]
    if len(gps) == 2 and abs(gps[0].offset_s - gps[1].offset_s) > DISAGREE_S:
        warnings.append(
            f"WARNING: {gps[0].device} and {gps[1].device} clocks disagree by "
            f"{gps[0].offset_s - gps[1].offset_s:+.3f} s (both claim GPS time)"
        )
    for topic, name in ((lf.TOPIC_VELODYNE_PACKETS, "vlp16"), (lf.TOPIC_INS_SOLUTION, "ins")):
        dev = np.asarray(tally.device.get(topic, []), dtype=np.int64)
        rx = np.asarray(tally.receive.get(topic, []), dtype=np.int64)
        if dev.size > 1:
            step = np.diff(dev) - np.diff(rx)
            k = int(np.argmax(np.abs(step)))
            if abs(int(step[k])) > JUMP_S * _NS:
                warnings.append(
                    f"WARNING: {name} clock jumps by {step[k] / _NS:+.3f} s against the host "
                    f"at message {k + 1}"
                )
    return clocks, warnings


def drive_info(path: str | Path, *, gap_factor: float = 3.0, recover: bool | None = None) -> DriveInfo:
    """Read a whole drive once and summarise it (bounded memory: two int64 per packet/message)."""
    path = Path(path)
    tally = _Tally()
    damage: list[str] = []
    try:
        with open_drive(path, recover=recover) as d:
            schemas, metadata, last_stats, crc_ok = _read_all(d, tally)
    except DamagedDriveError as e:
        if recover is False:
            raise
        damage.append(f"plain read: {str(e).removeprefix(f'{path}: ')}")
        tally = _Tally()
        d = open_drive(path, recover=True)
        with d:
            schemas, metadata, last_stats, crc_ok = _read_all(d, tally)
    closed = d.has_summary
    stopped = d.report.stopped_reason if d.recover else "footer"
    if d.recover:
        damage = [x.describe() for x in d.report.damage]
        if d.summary_problem is not None:
            damage.insert(0, d.summary_problem)
        if d.report.orphans:
            damage.append(f"{d.report.orphans} messages of channels whose channel record was lost (skipped)")
        if not tally.counts:
            raise DriveReadError(
                f"no readable messages recovered from {path} ({len(damage)} damaged stretches; "
                f"stopped: {stopped})"
            )
    tally.device_times()
    streams = []
    start = end = 0
    for topic in sorted(tally.counts):
        dev_list = tally.device.get(topic)
        t = np.sort(np.asarray(dev_list if dev_list else tally.receive.get(topic, []), dtype=np.int64))
        gaps, max_gap, missing, rate = _gaps(t, gap_factor)
        off = None
        if dev_list:
            neg, _ = lower_envelope_offset(np.asarray(tally.receive[topic]), np.asarray(dev_list))
            off = -neg / _NS
        else:  # raw chunks and bookkeeping: receive times have no cadence to count gaps against
            gaps, missing = 0, 0
        streams.append(
            StreamInfo(
                topic=topic,
                schema=schemas.get(topic, ""),
                messages=tally.counts[topic],
                first_ns=tally.spans[topic][0],
                last_ns=tally.spans[topic][1],
                rate_hz=rate,
                gaps=gaps,
                max_gap_s=max_gap,
                missing_estimate=missing,
                items=int(t.size),
                clock_offset_s=off,
                device_first_ns=int(t[0]) if dev_list else None,
                device_last_ns=int(t[-1]) if dev_list else None,
            )
        )
    if tally.spans:
        start = min(s[0] for s in tally.spans.values())
        end = max(s[1] for s in tally.spans.values())
    clocks, warnings = _clocks(tally, metadata)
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
        tuple(clocks),
        tuple(warnings),
        tuple(damage),
        crc_ok,
        tally.warning_lines(),
    )


def _read_all(
    d: Drive, tally: _Tally
) -> tuple[dict[str, str], dict[str, dict[str, str]], lf.RecorderStats | None, bool | None]:
    """(topics, metadata, last recorder stats, data CRC check) of one pass over every message."""
    schemas = d.topics()
    metadata = d.metadata()
    last_stats = None
    for m in d.messages():
        try:
            last_stats = tally.add(m) or last_stats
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
        timed = s.device_first_ns is not None
        gaps, missing = (str(s.gaps), str(s.missing_estimate)) if timed else ("-", "-")
        lines.append(
            f"  {s.topic:<22}{s.schema:<34}{s.messages:>8}{s.items:>9}{s.rate_hz:>10.2f}{gaps:>6}"
            f"{s.max_gap_s:>11.4f}{missing:>9}{off:>19}"
        )
    lines.append(f"  {'time (UTC)':<22}{'host first .. last':<54}device first .. last")
    for s in info.streams:
        dev = "-"
        if s.device_first_ns is not None and s.device_last_ns is not None:
            dev = f"{iso_utc(s.device_first_ns)} .. {iso_utc(s.device_last_ns)}"
        lines.append(f"  {s.topic:<22}{iso_utc(s.first_ns) + ' .. ' + iso_utc(s.last_ns):<54}{dev}")
    for c in info.clocks:
        lines.append(
            f"  clock {c.device}: {c.state}; {c.method}; device - host {c.offset_s:+.3f} s "
            f"from the fastest of {c.samples} deliveries "
            f"(the fastest 5 % within {c.delivery_spread_s * 1e3:.1f} ms)"
        )
    lines += [f"  {w}" for w in info.warnings]
    if info.status_warnings:
        lines.append(f"  recorder warnings: {'; '.join(info.status_warnings)}")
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
            lines.append(
                f"  recorder's clock estimate {dev}: {o['offset_s']:+.6f} s "
                f"(receive-delay spread {o['jitter_s']:.6f} s)"
            )
        if close.get(lf.KEY_WRITE_ERRORS, "0") != "0":
            lines.append(f"  WRITE ERRORS: {close[lf.KEY_WRITE_ERRORS]} ({close.get(lf.KEY_LAST_ERROR, '')})")
    return "\n".join(lines)
