"""The recorder's hook for live consumers (a viewer): what the writer loop hands on, and how.

An observer is called from the session's writer loop, so it must return at once and never block
(copy a reference into a bounded queue, drop when it is full): the loop writes the file. What it
receives is immutable (``bytes``, frozen records). An observer that raises is detached with a note;
the recording goes on. The recorder knows nothing of what an observer does with it (no rerun here).

Three hooks are optional (called only when an observer has them): ``status_part()`` (a short text
for the status line), ``label`` (its name in the report's notes), ``on_position_packet`` (a VLP-16
position packet, just written: the live correction's clock anchors) and ``on_end`` (the sources
are closed and every received item written; the observer finishes, in bounded time, and what it
hands to :meth:`~recorder.sources.session.RecordingSession.submit` until it returns is still
written before the file closes).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from recorder import logformat as lf
from recorder.records import InsSolution


@dataclass(frozen=True)
class StatusSnapshot:
    """One second of a live recording: the ``/recorder/stats`` counters and the ``/recorder/status``
    field state (with its warnings), as written into the drive."""

    stats: lf.RecorderStats
    status: lf.RecorderStatus


class SessionObserver(Protocol):
    """What :class:`~recorder.sources.session.RecordingSession` calls, from its writer loop."""

    def on_lidar_packet(self, receive_ns: int, payload: bytes) -> None:
        """A valid VLP-16 data packet, just written."""

    def on_ins_solution(self, receive_ns: int, solution: InsSolution) -> None:
        """A decoded INS solution, just written."""

    def on_status(self, snapshot: StatusSnapshot) -> None:
        """Once a second, after the stats and status were written (and once more at the end)."""
