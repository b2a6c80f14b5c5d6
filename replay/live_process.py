"""The live correction in a process of its own, so the engine never waits for the recorder's
threads, nor they for it (one interpreter lock each).

:class:`LiveCorrectionProcess` is the session observer in the recorder's process. Its
:class:`~replay.live_feed.LiveFeed` takes the writer loop's items as in a thread (never blocking);
a forwarder thread hands them through a pipe to the child, and a collector thread takes the
child's prescriptions back and hands each to the session (``RecordingSession.submit``), which
writes it as ``/prescription``. The child (started with ``spawn``: the recorder has threads)
runs a :class:`~replay.live_correct.LiveCorrection` on a feed filled from the pipe: the engine,
the prescriber and the sender, on the session's host clock rebuilt from its anchors. At the end
the child finishes its last slices and sends its :class:`~replay.live_correct.LiveReport`.
"""

from __future__ import annotations

import multiprocessing
import threading
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

from recorder import logformat as lf
from recorder.clock import HostClock
from recorder.sources.session import RecordConfig
from replay.live_correct import (
    END_TIMEOUT_S,
    CorrectSettings,
    LiveCorrection,
    LiveReport,
    check_record,
    report_lines,
    settings_record,
)
from replay.live_feed import END, LiveFeed
from replay.live_prescriber import LiveCounts

_POLL_S = 0.5


def child_main(
    items: Connection,
    results: Connection,
    settings: CorrectSettings,
    record: RecordConfig,
    anchors: tuple[int, int],
) -> None:
    """The correction process: items in, prescriptions and at last the report out."""
    feed = LiveFeed()
    correction = LiveCorrection(settings, record, feed=feed)
    correction.attach(HostClock.from_anchors(*anchors), results.send)  # only the sender thread sends
    try:
        while True:
            try:
                item = items.recv()
            except EOFError:  # the recorder is gone
                item = END
            if item is END:
                break
            feed.accept(item)
        correction.on_end()
        results.send(correction.report())
    finally:
        correction.close()
        results.close()


class LiveCorrectionProcess:
    """The recorder's side of a live correction running in a child process."""

    label = "live correction"

    def __init__(self, settings: CorrectSettings, record: RecordConfig) -> None:
        check_record(settings, record)
        self.settings = settings
        self.record = record
        self.feed = LiveFeed()
        self.on_lidar_packet = self.feed.on_lidar_packet
        self.on_ins_solution = self.feed.on_ins_solution
        self.on_position_packet = self.feed.on_position_packet
        self.on_status = self.feed.on_status
        self.report: LiveReport | None = None
        self.error: str | None = None
        self.received = 0
        self.late = 0
        self._proc: Any = None
        self._threads: list[threading.Thread] = []

    def attach(self, clock: HostClock, submit: Callable[[lf.PrescriptionMsg], None]) -> None:
        """Start the child on the session's clock; its prescriptions go to ``submit``."""
        ctx = multiprocessing.get_context("spawn")
        items_out, items_in = ctx.Pipe(duplex=False)[::-1]  # (send end, receive end)
        results_in, results_out = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(
            target=child_main,
            args=(items_in, results_out, self.settings, self.record, clock.anchors),
            name="live-correction",
            daemon=True,
        )
        self._proc.start()
        items_in.close()
        results_out.close()
        self._threads = [
            threading.Thread(target=self._forward, args=(items_out,), name="live-forward", daemon=True),
            threading.Thread(
                target=self._collect, args=(results_in, submit), name="live-collect", daemon=True
            ),
        ]
        for t in self._threads:
            t.start()

    def _forward(self, conn: Connection) -> None:
        """The feed's items to the child, in order, until the end marker."""
        try:
            while True:
                item = self.feed.get(_POLL_S)
                if item is None:
                    continue
                conn.send(item)
                if item is END:
                    return
        except OSError as exc:  # the child is gone: the recording goes on
            self.error = self.error or f"the live correction process stopped ({exc})"
        finally:
            conn.close()

    def _collect(self, conn: Connection, submit: Callable[[lf.PrescriptionMsg], None]) -> None:
        """The child's prescriptions to the session, then its report."""
        lead_ms = 1e3 * self.settings.prescription.lead_s
        try:
            while True:
                msg = conn.recv()
                if isinstance(msg, LiveReport):
                    self.report = msg
                    return
                submit(msg)
                self.received += 1
                self.late += msg.lead_ms < lead_ms
        except (EOFError, OSError):
            self.error = self.error or "the live correction process ended without its report"
        finally:
            conn.close()

    def on_end(self) -> None:
        """The sources are closed: the child finishes and reports (bounded wait)."""
        self.feed.end()
        for t in self._threads:
            t.join(END_TIMEOUT_S + 10)
        if self._proc is not None:
            self._proc.join(5)

    def close(self) -> None:
        if self._proc is not None and self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(5)

    def metadata(self) -> dict[str, str]:
        """The drive's ``canopycorr.prescription`` record of these settings."""
        return settings_record(self.settings)

    def status_part(self) -> str:
        backlog = self.feed.backlog
        return f"presc {self.received} late {self.late}" + (f" lag {backlog}" if backlog > 50 else "")

    def summary(self) -> list[str]:
        r = self.report or LiveReport(self.settings.model, LiveCounts(self.settings.prescription.lead_s))
        lines = report_lines(r)
        fd = self.feed
        lines.append(f"  in its own process; the hand-over's backlog peak {fd.peak_backlog} items")
        if fd.dropped:
            lines.append(f"  {fd.dropped} items dropped behind a hand-over backlog of {fd.max_backlog}")
        if self.error:
            lines.append(f"  error: {self.error}")
        return lines
