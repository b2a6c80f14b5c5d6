"""The live stream as a :class:`~replay.source.ScanSource`: the replay engine on a recording.

:class:`LiveSource` reads what a :class:`~replay.live_feed.LiveFeed` hands over from the
recorder's writer loop (in the engine's thread, never in the loop's): INS solutions grow a
:class:`~replay.live_timeline.LiveTimeline`, rotations are decoded with velodyne-decoder on device
time, and a decoded scan is yielded only once the INS covers it with settled distances (the
timeline's odometer has counted a sample after the scan's last point), so each scan meets the
timeline a file replay would build. The engine takes the current timeline per scan
(:meth:`LiveSource.scan_timeline`).

Device time of the LiDAR, as in a file replay (docs/log-format.md, "Clocks"): with PPS locked,
each rotation's top-of-hour stamps are resolved to the hour of the newest position packet's
``$GPRMC``; a free-running VLP-16 is mapped through the running lower envelope of its receive
delays and the INS's (the file replay uses the envelope of the whole drive).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Iterator

import numpy as np

from canopycorr.timeline import InsTimeline
from recorder import logformat as lf
from recorder.clock import TOP_OF_HOUR_US_MAX
from recorder.devicetime import (
    METHOD_ENVELOPE,
    METHOD_GPRMC,
    METHOD_HOST,
    LidarTimeBase,
    resolve_top_of_hour_array,
)
from recorder.sources.session import RecordConfig
from replay.drive_info import DriveFacts, drive_facts
from replay.lidar import LidarDecoder, Scan, TimeRange
from replay.live_feed import END, InsItem, LiveFeed, RotationItem
from replay.live_timeline import LiveTimeline
from replay.timebase import DriveTimes
from replay.truth_window import TruthWindow

#: Decoded scans waiting for the INS to cover them; beyond this the oldest is dropped (counted).
MAX_PENDING_SCANS = 50
LIVE_LABEL = "live stream"
_POLL_S = 0.2
_NS = 1_000_000_000
_EMPTY = np.zeros(0, dtype=np.int64)


class LiveSource:
    """A live recording as the engine's input (see the module docstring)."""

    def __init__(self, feed: LiveFeed, config: RecordConfig, *, timeline: LiveTimeline | None = None) -> None:
        self.feed = feed
        self.timeline = timeline if timeline is not None else LiveTimeline()
        self._info = drive_facts(LIVE_LABEL, config.metadata())
        self._stop = threading.Event()
        self._lidar_min_ns: int | None = None  # min(receive - device near receive) of data packets
        self._ins_min_ns: int | None = None  # min(receive - device) of INS samples
        self.scans_decoded = 0
        self.scans_uncovered = 0  # dropped: the INS never covered them
        self.max_wait_s = 0.0

    # --- ScanSource ----------------------------------------------------------------------------------
    @property
    def label(self) -> str:
        return LIVE_LABEL

    @property
    def recover(self) -> bool:
        return False

    @property
    def info(self) -> DriveFacts:
        return self._info

    @property
    def simulated(self) -> bool:
        return False  # no truth poses come with a live stream

    def times(self) -> DriveTimes:
        """No INS up front: the timeline grows (:meth:`scan_timeline`)."""
        return DriveTimes(LidarTimeBase(METHOD_HOST, _EMPTY, _EMPTY), None, None)

    def window_ns(self, window: TimeRange) -> tuple[int | None, int | None]:
        return None, None

    def truth_window(self, *, fed: bool = False) -> TruthWindow | None:
        return None

    def lidar_count(self) -> int | None:
        return None

    def scan_timeline(self, built: InsTimeline | None) -> InsTimeline | None:
        """The timeline for the scan just yielded: the live window, rebuilt when INS came."""
        return self.timeline.timeline()

    def stop(self) -> None:
        """End :meth:`scans` at its next poll (the feed's end marker ends it too)."""
        self._stop.set()

    def scans(
        self,
        *,
        start_ns: int | None = None,
        end_ns: int | None = None,
        model: str | None = None,
        time_base: LidarTimeBase | None = None,
        in_worker: bool = False,
    ) -> Iterator[Scan]:
        """Decoded rotations on device time, each once the INS covers it, until the feed ends."""
        decoder = LidarDecoder(model)
        pending: deque[Scan] = deque()
        index = 0
        ended = False
        while not ended and not self._stop.is_set():
            item = self.feed.get(_POLL_S)
            if item is None:
                continue
            if item is END:
                ended = True
            elif isinstance(item, InsItem):
                self._add_ins(item)
            elif isinstance(item, RotationItem):
                decoder.time_base = self._time_base(item)
                msg = lf.VelodyneScanMsg(
                    0, "", np.asarray(item.receive_ns, dtype=np.int64), list(item.packets)
                )
                pending.append(decoder.decode(index, msg, item.receive_ns[-1]))
                index += 1
                self.scans_decoded += 1
                if len(pending) > MAX_PENDING_SCANS:
                    pending.popleft()
                    self.scans_uncovered += 1
            yield from self._covered(pending)
        self.scans_uncovered += len(pending)

    # --- helpers -------------------------------------------------------------------------------------
    def _add_ins(self, item: InsItem) -> None:
        sol = item.solution
        t = sol.device_time_ns
        off = item.receive_ns - t
        self._ins_min_ns = off if self._ins_min_ns is None else min(self._ins_min_ns, off)
        self.timeline.add(
            t / _NS,
            sol.roll_deg,
            sol.pitch_deg,
            sol.yaw_deg,
            sol.latitude_deg,
            sol.longitude_deg,
            sol.altitude_m,
        )

    def _covered(self, pending: deque[Scan]) -> Iterator[Scan]:
        settled = self.timeline.settled_s
        while pending:
            scan = pending[0]
            end = scan.t0_s + float(scan.dt_s.max()) if scan.dt_s.size else scan.t0_s
            if end > settled:
                return
            pending.popleft()
            self.max_wait_s = max(self.max_wait_s, settled - end)
            yield scan

    def _time_base(self, item: RotationItem) -> LidarTimeBase:
        """Locked: the newest position packet's GPS hour; else the running envelope estimate."""
        if item.gps_minus_receive_ns is not None:
            anchor = np.array([item.receive_ns[0]], dtype=np.int64)
            return LidarTimeBase(METHOD_GPRMC, anchor, np.array([item.gps_minus_receive_ns], dtype=np.int64))
        toh = np.array([lf.vlp16_top_of_hour_us(p) for p in item.packets], dtype=np.int64)
        rx = np.asarray(item.receive_ns, dtype=np.int64)
        ok = (toh >= 0) & (toh < TOP_OF_HOUR_US_MAX)
        if ok.any():
            low = int((rx[ok] - resolve_top_of_hour_array(toh[ok], rx[ok])).min())
            self._lidar_min_ns = low if self._lidar_min_ns is None else min(self._lidar_min_ns, low)
        host_minus_dev = self._lidar_min_ns or 0
        if self._ins_min_ns is None:
            return LidarTimeBase(METHOD_HOST, _EMPTY, _EMPTY, host_minus_dev)
        # as recorder.devicetime.lidar_time_base: device -> host by the LiDAR's envelope,
        # host -> UTC by the INS's
        return LidarTimeBase(METHOD_ENVELOPE, _EMPTY, _EMPTY, host_minus_dev - self._ins_min_ns)
