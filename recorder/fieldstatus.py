"""Field status of a live recording: GNSS fix, satellites, INS status, PPS lock, speed, disk, warnings.

Fed by the session's writer loop (cheap calls, no I/O but one ``statvfs`` a second) and read once a
second into a :class:`~recorder.logformat.RecorderStatus`, written to ``/recorder/status`` beside
``/recorder/stats`` and shown in the status line.

What each protocol carries (docs/log-format.md, ``/recorder/status``):

- **Inertial Labs OPVT**: block 0x36 GNSS info 1 (bits 0-3 the position type: 0 single point,
  1 DGPS, 2 SBAS, 3 PPP, 4 RTK (other), 5 RTK narrow-int, i.e. fixed, 6.. other) and info 2
  (bits 0-1 the solution status, 0 = computed); block 0x3B satellites used; block 0x53 the unit
  status word, reported as the INS status (its bits are the device's). OPVT carries no INS
  solution status (block 0x54): the word is all there is.
- **NMEA**: ``$GPGGA`` quality (0 invalid, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float, others other)
  and satellites in use; NMEA has no INS status word: unknown.
- **VLP-16**: the PPS status of its position packets (byte 202).

Speed over ground is the INS velocity's horizontal norm, or, when the solution has none (NaN), the
distance between the last two positions over their device time.
"""

from __future__ import annotations

import math
import re
import shutil
from collections import deque
from collections.abc import Iterable, Sequence
from pathlib import Path

from recorder import logformat as lf
from recorder.protocols import ProtocolError
from recorder.protocols.inertiallabs import FrameParser, decode_opvt_payload
from recorder.protocols.nmea import split_sentence
from recorder.protocols.position import NMEA_OFFSET, PpsStatus
from recorder.records import InsSolution

SILENT_AFTER_S = 1.0
"""A configured stream with nothing received for longer than this is warned about."""
DISK_WARN_MINUTES = 10.0
"""Fewer minutes of disk than this at the current write rate is warned about."""
WRITE_RATE_WINDOW_S = 10.0
"""The write rate behind the minutes of disk left is averaged over this long."""
STATUS_LINE_WIDTH = 160
"""The live status line's width when the terminal's is unknown (it is cut to one terminal line)."""
STATUS_LINE_MAX = 400
"""The status line before it is fitted to the terminal."""
EARTH_RADIUS_M = 6_371_008.8
_ANY_TIME_NS = 1_700_000_000_000_000_000  # resolves the GPS week of solutions this module never uses
PPS_BYTE = NMEA_OFFSET - 4  # byte 202 of the position packet
PPS_NAMES = {int(p): p.name.lower() for p in PpsStatus}

#: Inertial Labs GNSS info 1, bits 0-3 (position type) -> fix state.
INERTIALLABS_FIX = {
    0: lf.FIX_SINGLE,
    1: lf.FIX_DGPS,
    2: lf.FIX_DGPS,  # SBAS
    3: lf.FIX_OTHER,  # PPP
    4: lf.FIX_RTK_FLOAT,  # "RTK (other)": not fixed
    5: lf.FIX_RTK_FIXED,  # "RTK (narrow-int)"
}
#: NMEA GGA quality -> fix state.
GGA_FIX = {0: lf.FIX_NONE, 1: lf.FIX_SINGLE, 2: lf.FIX_DGPS, 4: lf.FIX_RTK_FIXED, 5: lf.FIX_RTK_FLOAT}


def inertiallabs_fix(info1: int, info2: int) -> str:
    """The fix state of an OPVT's GNSS info bytes (no solution unless info 2's status is 0)."""
    if info2 & 0x03:
        return lf.FIX_NONE
    return INERTIALLABS_FIX.get(info1 & 0x0F, lf.FIX_OTHER)


class _GnssParser:
    """GNSS fields from the raw INS byte stream, parsed a second time beside the session's parser
    (which keeps only the :class:`InsSolution`); ``fix``/``satellites``/``ins_status`` hold the last."""

    def __init__(self, protocol: str) -> None:
        self.protocol = protocol
        self.fix = lf.FIX_UNKNOWN
        self.position_type = -1
        self.satellites = -1
        self.ins_status = -1
        self._frames = FrameParser() if protocol == lf.PROTOCOL_INERTIALLABS else None
        self._line = bytearray()

    def feed(self, chunk: bytes) -> None:
        if self._frames is not None:
            try:
                for frame, _sol in self._frames.feed(chunk, reference_ns=_ANY_TIME_NS):
                    d = decode_opvt_payload(memoryview(frame)[6:-2])
                    self.position_type = d.gnss_info1 & 0x0F
                    self.fix = inertiallabs_fix(d.gnss_info1, d.gnss_info2)
                    self.satellites = d.satellites
                    self.ins_status = d.unit_status
            except (ProtocolError, ValueError):
                pass  # the session's own parser counts it
            return
        buf = self._line
        buf += chunk
        while (nl := buf.find(b"\n")) >= 0:
            line = bytes(buf[: nl + 1])
            del buf[: nl + 1]
            if b"GGA," in line:
                self._gga(line[line.rfind(b"$") :])
        if len(buf) > 1024:
            buf.clear()

    def _gga(self, line: bytes) -> None:
        try:
            f = split_sentence(line).fields
            quality = int(f[5] or -1)
            sats = int(f[6]) if f[6] else -1
        except (ProtocolError, ValueError, IndexError):
            return
        self.position_type = quality
        self.fix = GGA_FIX.get(quality, lf.FIX_OTHER) if quality >= 0 else lf.FIX_UNKNOWN
        self.satellites = sats


def ground_speed(prev: InsSolution | None, sol: InsSolution) -> float:
    """Horizontal speed of ``sol``: its velocity, else the track from ``prev`` (NaN if neither)."""
    ve, vn = sol.velocity_enu_mps[0], sol.velocity_enu_mps[1]
    if not (math.isnan(ve) or math.isnan(vn)):
        return math.hypot(ve, vn)
    if prev is None or sol.device_time_ns <= prev.device_time_ns:
        return math.nan
    lat = math.radians(0.5 * (sol.latitude_deg + prev.latitude_deg))
    dn = math.radians(sol.latitude_deg - prev.latitude_deg) * EARTH_RADIUS_M
    de = math.radians(sol.longitude_deg - prev.longitude_deg) * EARTH_RADIUS_M * math.cos(lat)
    return math.hypot(de, dn) / ((sol.device_time_ns - prev.device_time_ns) / 1e9)


class FieldStatusTracker:
    """Collects the field state from the writer loop; :meth:`status` builds the second's message.

    ``streams`` are the configured stream names; :meth:`status` takes each one's received count
    (a stream whose count has not moved for more than :data:`SILENT_AFTER_S` is silent).
    """

    def __init__(
        self, out: Path, streams: tuple[str, ...], ins_protocol: str | None, start_mono: float
    ) -> None:
        self._dir = Path(out).resolve().parent
        self._gnss = _GnssParser(ins_protocol) if ins_protocol else None
        self._counts = dict.fromkeys(streams, 0)
        self._moved = dict.fromkeys(streams, start_mono)
        self.pps_status = -1
        self._ever_pps = False
        self._ever_rtk = False
        self._prev: InsSolution | None = None
        self.speed_mps = math.nan
        self._written: deque[tuple[float, int]] = deque()

    # --- fed per item ------------------------------------------------------------------------------
    def on_position(self, payload: bytes) -> None:
        """A valid position packet: its PPS status."""
        self.pps_status = payload[PPS_BYTE]
        self._ever_pps |= self.pps_status == PpsStatus.LOCKED

    def on_ins_raw(self, chunk: bytes) -> None:
        if self._gnss is not None:
            self._gnss.feed(chunk)

    def on_solution(self, sol: InsSolution) -> None:
        self.speed_mps = ground_speed(self._prev, sol)
        self._prev = sol

    # --- once a second -----------------------------------------------------------------------------
    def disk_free(self) -> int:
        try:
            return shutil.disk_usage(self._dir).free
        except OSError:
            return -1

    def status(
        self, now_ns: int, now_mono: float, received: dict[str, int], bytes_written: int
    ) -> lf.RecorderStatus:
        """This second's status; ``received`` is each stream's received count now."""
        warnings = []
        for name, count in received.items():
            if count != self._counts.get(name):
                self._counts[name], self._moved[name] = count, now_mono
            silent = now_mono - self._moved.get(name, now_mono)
            if silent > SILENT_AFTER_S:
                warnings.append(f"{name} silent {silent:.0f} s")
        g = self._gnss
        fix = g.fix if g is not None else lf.FIX_UNKNOWN
        self._ever_rtk |= fix == lf.FIX_RTK_FIXED
        if self._ever_rtk and fix != lf.FIX_RTK_FIXED:
            warnings.append(f"RTK fix lost ({fix})")
        if self._ever_pps and self.pps_status != PpsStatus.LOCKED:
            warnings.append(f"PPS lock lost ({PPS_NAMES.get(self.pps_status, 'unknown')})")
        free = self.disk_free()
        minutes = self._minutes_left(now_mono, bytes_written, free)
        if minutes < DISK_WARN_MINUTES:
            warnings.append(f"disk: {minutes:.1f} min left ({free / 1e9:.2f} GB free)")
        return lf.RecorderStatus(
            stamp_ns=now_ns,
            fix=fix,
            position_type=g.position_type if g is not None else -1,
            satellites=g.satellites if g is not None else -1,
            ins_status=g.ins_status if g is not None else -1,
            pps_status=self.pps_status,
            speed_mps=self.speed_mps,
            disk_free_bytes=free,
            disk_minutes_left=minutes,
            warnings=tuple(warnings),
        )

    def _minutes_left(self, now_mono: float, bytes_written: int, free: int) -> float:
        w = self._written
        w.append((now_mono, bytes_written))
        while len(w) > 2 and now_mono - w[0][0] > WRITE_RATE_WINDOW_S:
            w.popleft()
        (t0, b0), (t1, b1) = w[0], w[-1]
        if free < 0 or t1 <= t0 or b1 <= b0:
            return math.nan
        return free / ((b1 - b0) / (t1 - t0)) / 60.0


def status_text(status: lf.RecorderStatus) -> str:
    """The field part of the status line, e.g. ``rtk_fixed 14 sat ins 0x0000 | pps locked | 2.1 m/s``."""
    parts = []
    if status.fix != lf.FIX_UNKNOWN or status.satellites >= 0:
        sats = f" {status.satellites} sat" if status.satellites >= 0 else ""
        ins = f" ins {status.ins_status:#06x}" if status.ins_status >= 0 else ""
        parts.append(f"{status.fix}{sats}{ins}")
    if status.pps_status >= 0:
        parts.append(f"pps {PPS_NAMES.get(status.pps_status, status.pps_status)}")
    if not math.isnan(status.speed_mps):
        parts.append(f"{status.speed_mps:.1f} m/s")
    if status.disk_free_bytes >= 0:
        left = "" if math.isnan(status.disk_minutes_left) else f" {status.disk_minutes_left:.0f} min"
        parts.append(f"disk {status.disk_free_bytes / 1e9:.0f} GB{left}")
    return " | ".join(parts)


def one_line(uptime: str, warnings: tuple[str, ...], rest: list[str], width: int = STATUS_LINE_WIDTH) -> str:
    """The status line: uptime, the warnings (first, so a cut never hides them), then the rest, cut
    to ``width`` characters with ``...``."""
    parts = [uptime]
    if warnings:
        parts.append("!! " + "; ".join(warnings))
    line = " | ".join(parts + [r for r in rest if r])
    return line if len(line) <= width else line[: width - 3] + "..."


def one_line_fit(line: str, width: int) -> str:
    """``line`` cut (``...``) or padded to exactly ``width`` characters (it overwrites the last)."""
    width = max(width, 20)
    return line.ljust(width) if len(line) <= width else line[: width - 3] + "..."


_COUNTS = re.compile(r"[0-9.]+")


def warning_summary(seconds: Iterable[Sequence[str]]) -> tuple[str, ...]:
    """The warnings of a recording's ``/recorder/status`` seconds, each once as first said, with
    the seconds it was said: a count that only grows (``lidar silent 3 s`` -> ``4 s``) is one."""
    seen: dict[str, tuple[str, int]] = {}
    for warnings in seconds:
        for w in warnings:
            first, n = seen.get(_COUNTS.sub("#", w), (w, 0))
            seen[_COUNTS.sub("#", w)] = (first, n + 1)
    return tuple(f"{first} ({n} s)" for first, n in seen.values())
