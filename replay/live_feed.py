"""The live correction's side of the recorder's writer loop: what it takes, and how, never blocking.

:class:`LiveFeed` is a :class:`~recorder.sources.observer.SessionObserver`. Called from the writer
loop right after each item is written, it only groups and hands on references:

- data packets are grouped into rotations by the recorder's own rule (a new rotation where the
  block-0 azimuth wraps, after a receive gap, or at a packet limit), so the live scans are the
  file's ``/velodyne_packets`` messages;
- INS solutions get the week of a bare GPS ms-of-week from the VLP-16's ``$GPRMC`` date, as the
  writer does; until the first PPS-locked position packet (at most :data:`ANCHOR_WAIT_S` of
  receive time) they are held, so an early sample on the host's week cannot run ahead of the rest;
- rotations and solutions go, in order, into one unbounded queue (``SimpleQueue.put``: never blocks, never
  drops correction data); if the consumer falls behind, the backlog and its peak are counted
  and reported, and past :data:`MAX_BACKLOG` items new ones are dropped and counted (memory bound);
- the newest INS solutions are also kept in :attr:`LiveFeed.latest` (a tuple swapped whole), for
  the prescription sender to take the freshest pose without waiting behind the queue;
- the host clock's lead over device time is the lower envelope of ``receive - device`` of the
  INS samples (delays only add): :attr:`LiveFeed.host_minus_device_ns`.
"""

from __future__ import annotations

import queue
from dataclasses import dataclass, replace

from recorder import logformat as lf
from recorder.clock import resolve_ms_of_week
from recorder.devicetime import position_device_time
from recorder.records import InsSolution
from recorder.sources.observer import StatusSnapshot

#: Receive time (s) INS solutions are held waiting for a PPS-locked position packet's GPS date.
ANCHOR_WAIT_S = 2.0
#: Items (rotations, INS solutions) the consumer may lag before new ones drop.
MAX_BACKLOG = 20_000
#: Newest INS solutions kept for the sender.
LATEST = 16
#: The writer's rotation rules (recorder.writer.DriveWriter defaults).
MAX_SCAN_GAP_NS = 500_000_000
MAX_SCAN_PACKETS = 4000
_NS = 1_000_000_000


@dataclass(frozen=True)
class RotationItem:
    """One rotation's data packets, their receive times, and the GPS-minus-receive offset (ns) of
    the newest PPS-locked position packet when it was complete (None: none yet)."""

    packets: tuple[bytes, ...]
    receive_ns: tuple[int, ...]
    gps_minus_receive_ns: int | None


@dataclass(frozen=True)
class InsItem:
    receive_ns: int
    solution: InsSolution


END = object()
"""Put behind the last item when the recording ends."""


class LiveFeed:
    """The writer loop's hand-over to the live correction (see the module docstring)."""

    def __init__(self, *, max_backlog: int = MAX_BACKLOG) -> None:
        self._queue: queue.SimpleQueue[object] = queue.SimpleQueue()
        self.max_backlog = max_backlog
        self._packets: list[bytes] = []
        self._stamps: list[int] = []
        self._last_key = -1
        self._last_rx = 0
        self._gps_minus_rx: int | None = None
        self._held: list[InsItem] = []
        self._first_ins_rx: int | None = None
        self.latest: tuple[InsItem, ...] = ()
        self.host_minus_device_ns: int | None = None
        self.offered = 0
        self.dropped = 0
        self.peak_backlog = 0
        self.ended = False

    # --- the queue ---------------------------------------------------------------------------------
    def _put(self, item: object) -> None:
        self.offered += 1
        backlog = self._queue.qsize()
        if backlog > self.peak_backlog:
            self.peak_backlog = backlog
        if backlog >= self.max_backlog:
            self.dropped += 1
            return
        self._queue.put(item)

    def get(self, timeout_s: float) -> object | None:
        """The next item (or :data:`END`), None after ``timeout_s`` without one (consumer side)."""
        try:
            return self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None

    @property
    def backlog(self) -> int:
        return self._queue.qsize()

    # --- observer calls (the writer loop) ------------------------------------------------------------
    def on_lidar_packet(self, receive_ns: int, payload: bytes) -> None:
        key = lf.vlp16_first_azimuth(payload) % 36000
        if self._packets and (
            key < self._last_key
            or receive_ns - self._last_rx > MAX_SCAN_GAP_NS
            or len(self._packets) >= MAX_SCAN_PACKETS
        ):
            self._emit_rotation()
        self._packets.append(payload)
        self._stamps.append(receive_ns)
        self._last_key = key
        self._last_rx = receive_ns

    def _emit_rotation(self) -> None:
        if self._packets:
            self._put(RotationItem(tuple(self._packets), tuple(self._stamps), self._gps_minus_rx))
        self._packets, self._stamps, self._last_key = [], [], -1

    def on_position_packet(self, receive_ns: int, payload: bytes) -> None:
        _state, gps_ns = position_device_time(payload)
        if gps_ns is not None:  # rotations carry it on; the packet itself is not handed on
            self._gps_minus_rx = gps_ns - receive_ns
            self._release_held()

    def on_ins_solution(self, receive_ns: int, solution: InsSolution) -> None:
        if self._gps_minus_rx is not None and solution.gps_ms_of_week >= 0:
            t = resolve_ms_of_week(solution.gps_ms_of_week, receive_ns + self._gps_minus_rx)
            solution = replace(solution, device_time_ns=t)
        item = InsItem(receive_ns, solution)
        if self._gps_minus_rx is None and solution.gps_ms_of_week >= 0:
            if self._first_ins_rx is None:
                self._first_ins_rx = receive_ns
            if receive_ns - self._first_ins_rx < ANCHOR_WAIT_S * _NS:
                self._held.append(item)
                return
            self._release_held()
        self._hand_on(item)

    def _release_held(self) -> None:
        held, self._held = self._held, []
        for item in held:
            sol = item.solution
            if self._gps_minus_rx is not None and sol.gps_ms_of_week >= 0:
                t = resolve_ms_of_week(sol.gps_ms_of_week, item.receive_ns + self._gps_minus_rx)
                item = InsItem(item.receive_ns, replace(sol, device_time_ns=t))
            self._hand_on(item)

    def _hand_on(self, item: InsItem) -> None:
        offset = item.receive_ns - item.solution.device_time_ns
        if self.host_minus_device_ns is None or offset < self.host_minus_device_ns:
            self.host_minus_device_ns = offset
        self.latest = (*self.latest[-(LATEST - 1) :], item)
        self._put(item)

    def accept(self, item: object) -> None:
        """An item another feed already grouped and resolved (a live correction in a process of
        its own: :mod:`replay.live_process`), handed on as this feed's own."""
        if isinstance(item, InsItem):
            self._hand_on(item)
        elif item is END:
            self.ended = True
            self._queue.put(END)
        else:
            self._put(item)

    def on_status(self, snapshot: StatusSnapshot) -> None:
        """Nothing: the correction needs no once-a-second state."""

    def end(self) -> None:
        """The recording's sources are closed: the open rotation, then :data:`END`."""
        if self.ended:
            return
        self._release_held()
        self._emit_rotation()
        self.ended = True
        self._queue.put(END)  # always, even past the backlog limit: the consumer must stop
