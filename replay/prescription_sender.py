"""Prescriptions on the wire: the UDP target, the JSON datagram, and the just-in-time scheduler.

One prescription is one UDP datagram of UTF-8 JSON (docs/prescription.md, "Live correction"):

    {"row_start_m": 12.25, "row_end_m": 12.5, "distance_m": 2.44, "model": "rigid",
     "slice_index": 49, "t_arrive_ns": ..., "sent_ns": ..., "lead_ms": 118.2, "pose_age_ms": 6.1,
     "t_arrive_utc_ns": ..., "sections": [{"z_min_m": 0.5, "z_max_m": 1.0, "rate_pct": 60.0,
     "density_pts_m2": 131.2}, ...]}

``t_arrive_ns`` and ``sent_ns`` are integers on the host clock (ns since the epoch),
``t_arrive_utc_ns`` the arrival on device (GPS/UTC) time. :class:`SendScheduler` runs each
prescription's job in a thread of its own at its due host time; a job may ask to run again later
(the vehicle slowed down), and closing runs every job still waiting at once.
"""

from __future__ import annotations

import heapq
import itertools
import json
import socket
import threading
from collections.abc import Callable
from urllib.parse import urlsplit

from recorder import logformat as lf
from replay.errors import ReplayInputError

#: A job: called with ``final`` (the scheduler is closing: no more waiting); returns None when
#: done, or the host time (ns) to be called again.
Job = Callable[[bool], "int | None"]
CLOSE_TIMEOUT_S = 10.0


class PrescriptionTargetError(ReplayInputError):
    """``--prescription`` is not a ``udp://HOST:PORT`` address."""


def parse_target(url: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` -> (host, port); anything else is one :class:`PrescriptionTargetError`."""
    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = None
    if (
        parts.scheme != "udp"
        or not parts.hostname
        or port is None
        or port == 0
        or parts.path not in ("", "/")
    ):
        raise PrescriptionTargetError(f"--prescription must be udp://HOST:PORT (port 1-65535), got {url!r}")
    return parts.hostname, port


def datagram(msg: lf.PrescriptionMsg) -> bytes:
    """The prescription as one JSON datagram (the fields of the module docstring)."""
    body = {
        "row_start_m": msg.row_start_m,
        "row_end_m": msg.row_end_m,
        "distance_m": msg.distance_m,
        "model": msg.model,
        "slice_index": msg.slice_index,
        "t_arrive_ns": msg.t_arrive_ns,
        "sent_ns": msg.sent_ns,
        "lead_ms": round(msg.lead_ms, 3),
        "pose_age_ms": round(msg.pose_age_ms, 3),
        "t_arrive_utc_ns": msg.stamp_ns,
        "sections": [
            {"z_min_m": lo, "z_max_m": hi, "rate_pct": r, "density_pts_m2": round(d, 3)}
            for lo, hi, r, d in zip(msg.z_min_m, msg.z_max_m, msg.rate_pct, msg.density_pts_m2, strict=True)
        ],
    }
    return json.dumps(body, separators=(",", ":")).encode()


def parse_datagram(data: bytes) -> lf.PrescriptionMsg:
    """Inverse of :func:`datagram` (lead and age to the microsecond, density to 1e-3)."""
    try:
        d = json.loads(data)
        sections = d["sections"]
        return lf.PrescriptionMsg(
            stamp_ns=int(d["t_arrive_utc_ns"]),
            row_start_m=float(d["row_start_m"]),
            row_end_m=float(d["row_end_m"]),
            distance_m=float(d["distance_m"]),
            model=str(d["model"]),
            slice_index=int(d["slice_index"]),
            t_arrive_ns=int(d["t_arrive_ns"]),
            sent_ns=int(d["sent_ns"]),
            lead_ms=float(d["lead_ms"]),
            pose_age_ms=float(d["pose_age_ms"]),
            z_min_m=tuple(float(s["z_min_m"]) for s in sections),
            z_max_m=tuple(float(s["z_max_m"]) for s in sections),
            rate_pct=tuple(float(s["rate_pct"]) for s in sections),
            density_pts_m2=tuple(float(s["density_pts_m2"]) for s in sections),
        )
    except (ValueError, KeyError, TypeError) as exc:
        raise ReplayInputError(f"not a prescription datagram ({type(exc).__name__}: {exc})") from None


class UdpSender:
    """Sends datagrams to one ``udp://HOST:PORT``; errors are counted, never raised."""

    def __init__(self, url: str) -> None:
        self.host, self.port = parse_target(url)
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sent = 0
        self.errors = 0
        self.last_error: str | None = None

    def send(self, data: bytes) -> bool:
        try:
            self._sock.sendto(data, (self.host, self.port))
        except OSError as exc:
            self.errors += 1
            self.last_error = f"udp://{self.host}:{self.port}: {exc.strerror or exc}"
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        self._sock.close()


class SendScheduler:
    """Runs jobs at their due host times (``clock()`` ns), in order, in one thread of its own."""

    def __init__(self, clock: Callable[[], int], *, name: str = "prescription-sender") -> None:
        self._clock = clock
        self._heap: list[tuple[int, int, Job]] = []
        self._seq = itertools.count()
        self._cond = threading.Condition()
        self._closing = False
        self.error: str | None = None
        self.runs = 0
        self.max_wake_late_ms = 0.0  # how late past its due time a job started, at worst
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def at(self, due_ns: int, job: Job) -> None:
        """Run ``job`` at ``due_ns`` (at once when that is past)."""
        with self._cond:
            heapq.heappush(self._heap, (int(due_ns), next(self._seq), job))
            self._cond.notify()

    @property
    def waiting(self) -> int:
        return len(self._heap)

    def _next(self) -> tuple[int, Job, bool] | None:
        with self._cond:
            while True:
                if not self._heap:
                    if self._closing:
                        return None
                    self._cond.wait()
                    continue
                due = self._heap[0][0]
                now = self._clock()
                if self._closing or due <= now:
                    _, _, job = heapq.heappop(self._heap)
                    return due, job, self._closing
                self._cond.wait(timeout=(due - now) / 1e9)

    def _run(self) -> None:
        while (nxt := self._next()) is not None:
            due, job, final = nxt
            if not final:
                self.max_wake_late_ms = max(self.max_wake_late_ms, (self._clock() - due) / 1e6)
            try:
                again = job(final)
            except Exception as exc:  # one bad prescription must not stop the others
                self.error = self.error or f"{type(exc).__name__}: {exc}"
                continue
            self.runs += 1
            if again is not None and not final:
                self.at(again, job)

    def close(self, timeout_s: float = CLOSE_TIMEOUT_S) -> bool:
        """Run every waiting job now (``final``), end the thread; False if it did not end in time."""
        with self._cond:
            self._closing = True
            self._cond.notify()
        self._thread.join(timeout_s)
        return not self._thread.is_alive()
