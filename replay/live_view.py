"""The live view of a recording: the latest scan, the INS pose and track, the sensors' health.

``canopycorr record ... --spawn | --connect URL | --view-rrd PATH`` plugs a :class:`LiveView` into
the recording session as an observer (:mod:`recorder.sources.observer`). The view never slows the
recording:

- the session's writer loop only hands references on: data packets are grouped into rotations
  (at the block-0 azimuth wrap), INS solutions into batches, and each finished *frame* (a scan, a
  batch of solutions, a second's status) goes into one bounded queue with ``put_nowait``; when the
  queue is full the frame is dropped and counted. File data never waits for the view.
- one thread of its own (``live-view``) takes the frames, decodes the scan with velodyne-decoder,
  thins it for the viewer (every k-th point, about ``points_per_scan`` points a rotation; the file
  keeps every packet) and logs everything to Rerun (:mod:`blueprints.paths`, layout
  :mod:`blueprints.live`).
- closing puts an end marker behind the frames and waits a bounded time for the thread and the sink.
"""

from __future__ import annotations

import contextlib
import math
import queue
import re
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import velodyne_decoder as vd

from blueprints import paths
from blueprints.live import build_live_blueprint
from canopycorr.geodesy import LocalTangentPlane
from recorder import logformat as lf
from recorder.records import InsSolution
from recorder.sources.observer import StatusSnapshot
from replay.errors import ReplayError
from replay.rerun_log import attach_sink, new_recording

DEFAULT_VIEW_POINTS = 4000
"""Points of a rotation sent to the viewer (every k-th point); the file keeps them all."""
DEFAULT_VIEW_HZ = 10.0
"""Rotations a second sent to the viewer at most (by receive time; the others are skipped, not queued)."""
DEFAULT_QUEUE_FRAMES = 64
"""Frames (scans, INS batches, seconds) the view may lag behind before it drops new ones."""
INS_BATCH = 10
"""INS solutions handed over together (one frame)."""
MAX_SCAN_PACKETS = 4000
"""A rotation that never wraps is handed over after this many packets (about 5 s at 754/s)."""
TRACK_MIN_STEP_M = 0.5
TRACK_MAX_POINTS = 20_000
CLOSE_TIMEOUT_S = 5.0
HEADING_ARROW_M = 2.0
SCAN_RADIUS = 0.02
VLP16_PRODUCT_ID = 0x22
#: Fix states as a level for the time series (higher is better); other/unknown are not plotted.
FIX_LEVEL = {lf.FIX_NONE: 0, lf.FIX_SINGLE: 1, lf.FIX_DGPS: 2, lf.FIX_RTK_FLOAT: 3, lf.FIX_RTK_FIXED: 4}
_END = object()
_NUMBERS = re.compile(r"[0-9.]+")


class LiveViewError(ReplayError):
    """The live view could not start (bad option, no viewer)."""


@dataclass(frozen=True)
class ScanFrame:
    """One rotation's data packets and their receive times."""

    packets: tuple[bytes, ...]
    receive_ns: tuple[int, ...]


@dataclass(frozen=True)
class InsFrame:
    """A batch of INS solutions with their receive times."""

    solutions: tuple[tuple[int, InsSolution], ...]


@dataclass(frozen=True)
class ViewCounts:
    """What the view took, showed and dropped."""

    offered: int
    dropped: int
    shown: int
    scans_shown: int
    points_shown: int
    scans_skipped: int = 0
    """Rotations not offered at all: above the view's scan rate."""

    @property
    def drop_rate(self) -> float:
        return self.dropped / self.offered if self.offered else 0.0


def open_live_recording(
    *, rrd: str | Path | None = None, spawn: bool = False, connect: str | None = None
) -> rr.RecordingStream:
    """A recording stream with the live layout as default, to a file, a spawned or a remote viewer."""
    rec = new_recording(paths.LIVE_APP_ID)
    if not attach_sink(rec, build_live_blueprint(), rrd=rrd, spawn=spawn, connect=connect):
        raise LiveViewError("the live view needs --spawn, --connect URL or --view-rrd PATH")
    return rec


class LiveView:
    """A :class:`~recorder.sources.observer.SessionObserver` that shows the recording in Rerun."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        *,
        points_per_scan: int = DEFAULT_VIEW_POINTS,
        queue_frames: int = DEFAULT_QUEUE_FRAMES,
        model: str = "VLP16",
        max_scans_hz: float = DEFAULT_VIEW_HZ,
    ) -> None:
        if points_per_scan < 1:
            raise LiveViewError(f"--view-points {points_per_scan}: give at least 1 point per rotation")
        if not max_scans_hz > 0:
            raise LiveViewError(f"view rate {max_scans_hz}: give a positive number of scans a second")
        if queue_frames < 1:
            raise LiveViewError(f"view queue of {queue_frames} frames: give at least 1")
        self._rec = rec
        self._queue: queue.Queue[object] = queue.Queue(maxsize=queue_frames)
        self._painter = _Painter(rec, points_per_scan, model)
        self._packets: list[bytes] = []
        self._stamps: list[int] = []
        self._last_azimuth = -1
        self._scan_gap_ns = round(1e9 / max_scans_hz)
        self._next_scan_ns = 0
        self._skipped = 0
        self._ins: list[tuple[int, InsSolution]] = []
        self._offered = 0
        self._dropped = 0
        self._shown = 0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="live-view", daemon=True)
        self._thread.start()

    # --- the writer loop's side: never blocks ------------------------------------------------------
    def _offer(self, frame: object) -> None:
        self._offered += 1
        try:
            self._queue.put_nowait(frame)
        except queue.Full:
            self._dropped += 1

    def on_lidar_packet(self, receive_ns: int, payload: bytes) -> None:
        azimuth = payload[2] | (payload[3] << 8)
        if self._packets and (azimuth < self._last_azimuth or len(self._packets) >= MAX_SCAN_PACKETS):
            if self._stamps[0] >= self._next_scan_ns:
                self._offer(ScanFrame(tuple(self._packets), tuple(self._stamps)))
                self._next_scan_ns = self._stamps[0] + self._scan_gap_ns
            else:
                self._skipped += 1
            self._packets, self._stamps = [], []
        self._last_azimuth = azimuth
        self._packets.append(payload)
        self._stamps.append(receive_ns)

    def on_ins_solution(self, receive_ns: int, solution: InsSolution) -> None:
        self._ins.append((receive_ns, solution))
        if len(self._ins) >= INS_BATCH:
            self._offer(InsFrame(tuple(self._ins)))
            self._ins = []

    def on_status(self, snapshot: StatusSnapshot) -> None:
        if self._ins:
            self._offer(InsFrame(tuple(self._ins)))
            self._ins = []
        self._offer(snapshot)

    # --- the view thread -----------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            frame = self._queue.get()
            if frame is _END:
                return
            try:
                self._painter.draw(frame)
                self._shown += 1
            except Exception as exc:  # the view is best effort: say it once, keep draining
                if self.error is None:
                    self.error = f"{type(exc).__name__}: {exc}"

    def counts(self) -> ViewCounts:
        return ViewCounts(
            self._offered,
            self._dropped,
            self._shown,
            self._painter.scans,
            self._painter.points,
            self._skipped,
        )

    def close(self) -> ViewCounts:
        """Let the thread show what is queued (bounded wait), end it, flush the sink."""
        try:
            self._queue.put(_END, timeout=CLOSE_TIMEOUT_S)
        except queue.Full:
            self.error = self.error or "the view did not keep up at the end"
        self._thread.join(CLOSE_TIMEOUT_S)
        try:
            self._rec.flush(timeout_sec=CLOSE_TIMEOUT_S)
        except RuntimeError as exc:
            self.error = self.error or (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        finally:
            with contextlib.suppress(RuntimeError):  # ends the sink (an .rrd gets its footer)
                self._rec.disconnect()
        return self.counts()

    def summary(self) -> str:
        c = self.counts()
        text = (
            f"live view: {c.scans_shown} scans shown ({c.points_shown} points; {c.scans_skipped} skipped "
            "above the view rate), "
            f"{c.dropped} of {c.offered} frames dropped ({100 * c.drop_rate:.1f} %)"
        )
        return text + (f"; {self.error}" if self.error else "")


class _Painter:
    """Everything the view thread logs (one instance, used by that thread only)."""

    def __init__(self, rec: rr.RecordingStream, points_per_scan: int, model: str) -> None:
        self.rec = rec
        self.points_per_scan = points_per_scan
        config = vd.Config()
        self._patch: int | None = None
        if model == "VLP16":  # early VLP-16 firmware writes the HDL-32E's id (docs/architecture.md)
            config.model = vd.Model.VLP16
            self._patch = VLP16_PRODUCT_ID
        self._decoder = vd.StreamDecoder(config)
        self._plane: LocalTangentPlane | None = None
        self._track_ll: list[tuple[float, float]] = []
        self._track_en: list[tuple[float, float]] = []
        self._warnings: dict[str, str] = {}
        self.scans = 0
        self.points = 0
        rec.log(paths.LIVE, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def _time(self, t_ns: int) -> None:
        self.rec.set_time(paths.TIMELINE_CLOCK, timestamp=np.datetime64(int(t_ns), "ns"))

    def draw(self, frame: object) -> None:
        if isinstance(frame, ScanFrame):
            self._scan(frame)
        elif isinstance(frame, InsFrame):
            self._ins(frame)
        elif isinstance(frame, StatusSnapshot):
            self._status(frame)

    def _scan(self, frame: ScanFrame) -> None:
        patch = self._patch
        pieces = []
        for t, p in zip(frame.receive_ns, frame.packets, strict=True):
            data = p if patch is None or p[1205] == patch else p[:1205] + bytes((patch,))
            out = self._decoder.decode(t / 1e9, data)
            if out is not None:
                pieces.append(out[1])
        out = self._decoder.finish()
        if out is not None:
            pieces.append(out[1])
        cloud = np.concatenate(pieces) if pieces else np.zeros((0, 3), np.float32)
        step = max(1, math.ceil(len(cloud) / self.points_per_scan))
        xyz = np.ascontiguousarray(cloud[::step, :3])
        self._time(frame.receive_ns[0])
        self.rec.log(paths.LIVE_SCAN, rr.Points3D(xyz, radii=SCAN_RADIUS))
        self.scans += 1
        self.points += len(xyz)

    def _ins(self, frame: InsFrame) -> None:
        t, last = frame.solutions[-1]
        for _, sol in frame.solutions:
            if math.isnan(sol.latitude_deg) or math.isnan(sol.longitude_deg):
                continue
            if self._plane is None:
                self._plane = LocalTangentPlane(sol.latitude_deg, sol.longitude_deg, sol.altitude_m)
            e, n, _ = self._plane.to_enu(sol.latitude_deg, sol.longitude_deg, sol.altitude_m)
            prev = self._track_en[-1] if self._track_en else None
            if prev is None or math.hypot(e - prev[0], n - prev[1]) >= TRACK_MIN_STEP_M:
                self._track_en.append((float(e), float(n)))
                self._track_ll.append((sol.latitude_deg, sol.longitude_deg))
                if len(self._track_en) > TRACK_MAX_POINTS:  # keep the drive's shape: every other point
                    self._track_en, self._track_ll = self._track_en[::2], self._track_ll[::2]
        if self._plane is None or math.isnan(last.latitude_deg):
            return
        self._time(t)
        self.rec.log(paths.LIVE_MAP_POSITION, rr.GeoPoints(lat_lon=[[last.latitude_deg, last.longitude_deg]]))
        e, n, _ = self._plane.to_enu(last.latitude_deg, last.longitude_deg, last.altitude_m)
        yaw = math.radians(last.yaw_deg)  # clockwise from north: east = sin, north = cos
        arrow = [HEADING_ARROW_M * math.sin(yaw), HEADING_ARROW_M * math.cos(yaw)]
        self.rec.log(paths.LIVE_LOCAL_VEHICLE, rr.Arrows2D(vectors=[arrow], origins=[[float(e), float(n)]]))

    def _scalar(self, group: str, name: str, value: float) -> None:
        if not math.isnan(value):
            self.rec.log(paths.live_series(group, name), rr.Scalars(float(value)))

    def _status(self, snap: StatusSnapshot) -> None:
        s, st = snap.stats, snap.status
        self._time(s.stamp_ns)
        for ss in s.streams:
            self._scalar("rate", ss.name, ss.rate_hz)
            self._scalar("dropped", ss.name, ss.dropped)
            self._scalar("malformed", ss.name, ss.malformed)
            if ss.offset_valid:
                self._scalar("offset", ss.name, ss.clock_offset_s)
        if st.fix in FIX_LEVEL:
            self._scalar("gnss", "fix_level", FIX_LEVEL[st.fix])
        if st.satellites >= 0:
            self._scalar("gnss", "satellites", st.satellites)
        if st.pps_status >= 0:
            self._scalar("gnss", "pps_status", st.pps_status)
        self._scalar("gnss", "speed_mps", st.speed_mps)
        if st.disk_free_bytes >= 0:
            self._scalar("disk", "free_gb", st.disk_free_bytes / 1e9)
        self._scalar("disk", "minutes_left", st.disk_minutes_left)
        self._warn(st.warnings)
        if len(self._track_ll) >= 2:
            self.rec.log(paths.LIVE_MAP_TRACK, rr.GeoLineStrings(lat_lon=[self._track_ll]))
            self.rec.log(paths.LIVE_LOCAL_TRACK, rr.LineStrips2D([self._track_en]))

    def _warn(self, warnings: tuple[str, ...]) -> None:
        """Each warning as it starts (WARN) and once it clears (INFO); a count that only grows
        (``lidar silent 3 s`` -> ``4 s``) is the same warning."""
        now = {_NUMBERS.sub("#", w): w for w in warnings}
        for key, text in now.items():
            if key not in self._warnings:
                self.rec.log(paths.LIVE_WARNINGS, rr.TextLog(text, level=rr.TextLogLevel.WARN))
        for key, text in self._warnings.items():
            if key not in now:
                self.rec.log(paths.LIVE_WARNINGS, rr.TextLog(f"cleared: {text}", level=rr.TextLogLevel.INFO))
        self._warnings = now


def live_view_from_args(args: object) -> LiveView | None:
    """The view the ``record`` options ask for (``--spawn``, ``--connect``, ``--view-rrd``), or None."""
    rrd = getattr(args, "view_rrd", None)
    spawn = bool(getattr(args, "spawn", False))
    connect = getattr(args, "connect", None)
    if rrd is None and not spawn and connect is None:
        return None
    points = int(getattr(args, "view_points", DEFAULT_VIEW_POINTS))
    if points < 1:
        raise LiveViewError(f"--view-points {points}: give at least 1 point per rotation")
    rec = open_live_recording(rrd=rrd, spawn=spawn, connect=connect)
    return LiveView(rec, points_per_scan=points)
