"""``canopycorr record --correct``: the replay engine on the live stream, prescriptions just in time.

:class:`LiveCorrection` plugs into the recording session as an observer. The writer loop hands
packets and solutions to a :class:`~replay.live_feed.LiveFeed` (never blocking, never dropping
correction data); one thread (``live-correction``) runs :func:`replay.engine.run_replay` on a
:class:`~replay.live_source.LiveSource` with the tree stage off and the
:class:`~replay.live_prescriber.LivePrescriber` as its only stage; one more
(``prescription-sender``) sends each prescription at its due time and hands it back to the session
(``RecordingSession.submit``), which writes it as ``/prescription``.

Why a thread and not a process: the engine's work per rotation is a few milliseconds of numpy
and velodyne-decoder; a thread shares the packets and the newest INS samples without copying or
a second decode, and ``python -m benchmarks live_correct`` finds the file complete with both cores
busy (benchmarks/README.md). At the end (the session's ``on_end``) the engine finishes the last
slices and every prescription still waiting is sent at once, before the file is closed.
"""

from __future__ import annotations

import argparse
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace

from canopycorr.correction import DEFAULT_MODEL
from recorder import logformat as lf
from recorder.sources.session import RecordConfig
from replay.config import ReplayConfig
from replay.engine import run_replay
from replay.errors import ReplayInputError
from replay.live_feed import LiveFeed
from replay.live_options import distances_of
from replay.live_prescriber import LivePrescriber, percentiles
from replay.live_source import LiveSource
from replay.live_timeline import LiveTimeline
from replay.prescribe import PrescriptionConfig
from replay.prescription_options import prescription_config_from_args
from replay.prescription_sender import SendScheduler, UdpSender, parse_target
from replay.prescription_stage import mount_height

#: Seconds the end waits for the engine to finish the last scans.
END_TIMEOUT_S = 20.0


@dataclass(frozen=True)
class CorrectSettings:
    """What ``record --correct`` asked for: the prescriptions, their model, where to send them."""

    prescription: PrescriptionConfig
    model: str
    target: str | None = None


class LiveCorrection:
    """The live correction as a session observer (see the module docstring)."""

    label = "live correction"

    def __init__(self, settings: CorrectSettings, record: RecordConfig) -> None:
        if settings.target is not None:
            parse_target(settings.target)
        if record.lidar is None or record.ins is None:
            raise ReplayInputError("record --correct needs both --lidar and --ins")
        self.feed = LiveFeed()
        self.timeline = LiveTimeline(max_gap_s=ReplayConfig().ins_max_gap_s)
        self.source = LiveSource(self.feed, record, timeline=self.timeline)
        height = mount_height(self.source.info)  # as the offline twin takes it from the drive
        self.settings = replace(settings, prescription=replace(settings.prescription, mount_height_m=height))
        self.sender = UdpSender(settings.target) if settings.target else None
        # the writer loop calls these directly: no extra frame per packet
        self.on_lidar_packet = self.feed.on_lidar_packet
        self.on_ins_solution = self.feed.on_ins_solution
        self.on_position_packet = self.feed.on_position_packet
        self.on_status = self.feed.on_status
        self.scheduler: SendScheduler | None = None
        self.prescriber: LivePrescriber | None = None
        self.error: str | None = None
        self.stats_note = ""
        self._thread: threading.Thread | None = None

    def attach(self, clock: Callable[[], int], submit: Callable[[lf.PrescriptionMsg], None]) -> None:
        """Start on the session's host clock, writing each prescription through ``submit``."""
        self.scheduler = SendScheduler(clock)
        self.prescriber = LivePrescriber(
            self.settings.prescription,
            self.settings.model,
            self.feed,
            self.timeline,
            clock,
            self.scheduler,
            sender=self.sender,
            submit=submit,
        )
        self._thread = threading.Thread(target=self._run, name="live-correction", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        assert self.prescriber is not None
        config = ReplayConfig(
            models=(DEFAULT_MODEL,),
            distances_m=self.settings.prescription.distances_m,
            workers=0,
            trees=False,
        )
        try:
            out = run_replay(self.source, config, stages=[self.prescriber])
            self.stats_note = f"{out.stats.scans} scans"
        except Exception as exc:  # said in the report; the recording goes on
            self.error = f"{type(exc).__name__}: {exc}"
            self.source.stop()

    def on_end(self) -> None:
        """The sources are closed: the last scans, the last slices, every waiting prescription."""
        self.feed.end()
        if self._thread is not None:
            self._thread.join(END_TIMEOUT_S)
            if self._thread.is_alive():
                self.error = self.error or f"the engine did not finish within {END_TIMEOUT_S:g} s"
                self.source.stop()
        if self.scheduler is not None and not self.scheduler.close():
            self.error = self.error or "the prescription sender did not finish"

    def close(self) -> None:
        """Release the socket (after :meth:`on_end`, or when the session never ran)."""
        self.source.stop()
        if self.scheduler is not None:
            self.scheduler.close(timeout_s=1.0)
        if self.sender is not None:
            self.sender.close()

    def status_part(self) -> str:
        """``presc N late L`` (and the backlog when the engine lags), for the status line."""
        if self.prescriber is None:
            return ""
        c = self.prescriber.counts
        text = f"presc {c.total} late {c.late}"
        backlog = self.feed.backlog
        return text + (f" lag {backlog}" if backlog > 50 else "")

    def summary(self) -> list[str]:
        """The report's lines: counts per distance, lead and pose age, late ones, what was lost."""
        lines = []
        if self.prescriber is not None:
            c = self.prescriber.counts
            per = ", ".join(f"{d:g} m: {n}" for d, n in sorted(c.sent.items())) or "none"
            lead = percentiles(c.lead_ms)
            age = percentiles(c.pose_age_ms)
            lines.append(
                f"live correction ({self.settings.model}): {c.total} prescriptions ({per}; {c.empty} empty), "
                f"{c.late} late (lead < {1e3 * c.lead_s:g} ms), {c.unsent} not yet due at the end (not sent)"
            )
            lines.append(
                f"  lead_ms p50/p99/max {lead[0]:.1f}/{lead[1]:.1f}/{lead[2]:.1f}, "
                f"pose_age_ms p50/p99/max {age[0]:.1f}/{age[1]:.1f}/{age[2]:.1f}"
            )
            acc = self.prescriber.accumulator
            if acc.points_late:
                lines.append(f"  {acc.points_late} canopy points came after their slice was sent (dropped)")
        fd, src = self.feed, self.source
        lost = []
        if fd.dropped:
            lost.append(f"{fd.dropped} items dropped behind a backlog of {fd.max_backlog}")
        if src.scans_uncovered:
            lost.append(f"{src.scans_uncovered} scans the INS never covered")
        if lost:
            lines.append("  " + "; ".join(lost))
        lines.append(f"  engine backlog peak {fd.peak_backlog} items; {self.stats_note or 'no scans'}")
        if self.sender is not None and self.sender.errors:
            lines.append(f"  {self.sender.errors} datagrams not sent ({self.sender.last_error})")
        if self.scheduler is not None and self.scheduler.error:
            lines.append(f"  a prescription failed: {self.scheduler.error}")
        if self.error:
            lines.append(f"  error: {self.error}")
        return lines


def live_correction_from_args(args: argparse.Namespace, record: RecordConfig) -> LiveCorrection:
    """The correction ``record --correct ...`` asks for (options checked here, one line each)."""
    if not getattr(args, "correct", False):
        raise ReplayInputError("the live correction needs --correct")
    target = getattr(args, "prescription", None)
    if target is not None:
        parse_target(target)
    model = getattr(args, "model", DEFAULT_MODEL)
    config = prescription_config_from_args(args, distances_m=distances_of(args), models=[model])
    ReplayConfig(distances_m=config.distances_m)  # the replay's own distance checks (one line each)
    return LiveCorrection(CorrectSettings(replace(config, models=(model,)), model, target), record)


__all__ = ["CorrectSettings", "LiveCorrection", "live_correction_from_args"]
