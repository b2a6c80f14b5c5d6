"""``canopycorr record --correct``: the replay engine on the live stream, prescriptions just in time.

:class:`LiveCorrection` plugs into the recording session as an observer. The writer loop hands
packets and solutions to a :class:`~replay.live_feed.LiveFeed` (never blocking, never dropping
correction data); one thread (``live-correction``) runs :func:`replay.engine.run_replay` on a
:class:`~replay.live_source.LiveSource` with the tree stage off and the
:class:`~replay.live_prescriber.LivePrescriber` as its only stage; one more
(``prescription-sender``) sends each prescription at its due time and hands it back to the session
(``RecordingSession.submit``), which writes it as ``/prescription``.

Where the engine runs: by default in a process of its own (:mod:`replay.live_process`, which runs
this same class there on a feed filled through a pipe), with ``--correct-engine thread`` in a
thread here. Measured with both cores held by busy loops (``python -m benchmarks live_correct``,
benchmarks/README.md), neither loses anything from the file, but in a thread the engine shares
the recorder's interpreter lock with its receive and writer threads and fell seconds behind
(77-91 % of the prescriptions in time), in a process of its own it fell behind less (96-97 %).
At the end (the session's
``on_end``) the engine finishes the last slices before the file is closed; what is not yet due
is not sent.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace

from canopycorr.correction import DEFAULT_MODEL
from recorder import logformat as lf
from recorder.clock import HostClock
from recorder.sources.session import RecordConfig
from replay.config import ReplayConfig
from replay.engine import run_replay
from replay.errors import ReplayInputError
from replay.live_feed import LiveFeed
from replay.live_prescriber import LiveCounts, LivePrescriber, percentiles
from replay.live_source import LiveSource
from replay.live_timeline import LiveTimeline
from replay.prescribe import PrescriptionConfig
from replay.prescription_sender import SendScheduler, UdpSender, parse_target
from replay.prescription_stage import mount_height

#: Seconds the end waits for the engine to finish the last scans.
END_TIMEOUT_S = 20.0
ENGINE_PROCESS = "process"
ENGINE_THREAD = "thread"
#: Where the engine runs: a process of its own (the default) or a thread of the recorder's.
ENGINES = (ENGINE_PROCESS, ENGINE_THREAD)


@dataclass(frozen=True)
class CorrectSettings:
    """What ``record --correct`` asked for: the prescriptions, their model, where to send them,
    where the engine runs."""

    prescription: PrescriptionConfig
    model: str
    target: str | None = None
    engine: str = ENGINE_PROCESS


@dataclass(frozen=True)
class LiveReport:
    """How a live correction went (sent from a correction process to the recorder at its end)."""

    model: str
    counts: LiveCounts
    points_late: int = 0
    dropped: int = 0
    max_backlog: int = 0
    peak_backlog: int = 0
    scans_uncovered: int = 0
    scans: int = 0
    send_errors: int = 0
    last_send_error: str | None = None
    failed_prescription: str | None = None
    error: str | None = None


def report_lines(r: LiveReport) -> list[str]:
    """The record command's lines: counts per distance, lead and pose age, late ones, what was lost."""
    c = r.counts
    per = ", ".join(f"{d:g} m: {n}" for d, n in sorted(c.sent.items())) or "none"
    lead, age = percentiles(c.lead_ms), percentiles(c.pose_age_ms)
    lines = [
        f"live correction ({r.model}): {c.total} prescriptions ({per}; {c.empty} empty), "
        f"{c.late} late (lead < {1e3 * c.lead_s:g} ms), {c.unsent} not yet due at the end (not sent)",
        f"  lead_ms p50/p99/max {lead[0]:.1f}/{lead[1]:.1f}/{lead[2]:.1f}, "
        f"pose_age_ms p50/p99/max {age[0]:.1f}/{age[1]:.1f}/{age[2]:.1f}; {r.scans} scans",
    ]
    lost = []
    if r.points_late:
        lost.append(f"{r.points_late} canopy points came after their slice was complete (not used)")
    if r.dropped:
        lost.append(f"{r.dropped} items dropped behind a backlog of {r.max_backlog}")
    if r.scans_uncovered:
        lost.append(f"{r.scans_uncovered} scans the INS never covered")
    lost.append(f"engine backlog peak {r.peak_backlog} items")
    if r.send_errors:
        lost.append(f"{r.send_errors} datagrams not sent ({r.last_send_error})")
    if r.failed_prescription:
        lost.append(f"a prescription failed: {r.failed_prescription}")
    if r.error:
        lost.append(f"error: {r.error}")
    return [*lines, "  " + "; ".join(lost)]


def settings_record(settings: CorrectSettings) -> dict[str, str]:
    """The ``canopycorr.prescription`` metadata record of a live correction's settings."""
    cfg = settings.prescription
    values = {
        "model": settings.model,
        "distances_m": list(cfg.distances_m),
        "slice_m": cfg.slice_m,
        "sections_m": [[s.z_min_m, s.z_max_m] for s in cfg.sections],
        "rate_table": {
            "density_pts_m2": list(cfg.table.density_pts_m2),
            "rate_pct": list(cfg.table.rate_pct),
        },
        "lead_s": cfg.lead_s,
        "mount_height_m": cfg.mount_height_m,
        "engine": settings.engine,
        "target": settings.target,
    }
    return {lf.KEY_SETTINGS: json.dumps(values)}


def check_record(settings: CorrectSettings, record: RecordConfig) -> None:
    """The target and the streams a live correction needs, one line each."""
    if settings.target is not None:
        parse_target(settings.target)
    if record.lidar is None or record.ins is None:
        raise ReplayInputError("record --correct needs both --lidar and --ins")
    if settings.engine not in ENGINES:
        raise ReplayInputError(
            f"--correct-engine must be one of {', '.join(ENGINES)}, got {settings.engine!r}"
        )


class LiveCorrection:
    """The live correction as a session observer, its engine in a thread (see the module docstring)."""

    label = "live correction"

    def __init__(
        self, settings: CorrectSettings, record: RecordConfig, *, feed: LiveFeed | None = None
    ) -> None:
        check_record(settings, record)
        self.feed = feed if feed is not None else LiveFeed()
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
        self.scans = 0
        self._thread: threading.Thread | None = None

    def attach(self, clock: HostClock, submit: Callable[[lf.PrescriptionMsg], None]) -> None:
        """Start on the session's host clock, writing each prescription through ``submit``."""
        self.scheduler = SendScheduler(clock.now_ns)
        self.prescriber = LivePrescriber(
            self.settings.prescription,
            self.settings.model,
            self.feed,
            self.timeline,
            clock.now_ns,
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
            self.scans = run_replay(self.source, config, stages=[self.prescriber]).stats.scans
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
        backlog = self.feed.backlog
        return f"presc {c.total} late {c.late}" + (f" lag {backlog}" if backlog > 50 else "")

    def report(self) -> LiveReport:
        p = self.prescriber
        fd, src, tx = self.feed, self.source, self.sender
        return LiveReport(
            model=self.settings.model,
            counts=p.counts if p is not None else LiveCounts(self.settings.prescription.lead_s),
            points_late=p.accumulator.points_late if p is not None else 0,
            dropped=fd.dropped,
            max_backlog=fd.max_backlog,
            peak_backlog=fd.peak_backlog,
            scans_uncovered=src.scans_uncovered,
            scans=self.scans,
            send_errors=tx.errors if tx is not None else 0,
            last_send_error=tx.last_error if tx is not None else None,
            failed_prescription=self.scheduler.error if self.scheduler is not None else None,
            error=self.error,
        )

    def summary(self) -> list[str]:
        return report_lines(self.report())

    def metadata(self) -> dict[str, str]:
        """The drive's ``canopycorr.prescription`` record of these settings."""
        return settings_record(self.settings)


__all__ = [
    "ENGINES",
    "CorrectSettings",
    "LiveCorrection",
    "LiveReport",
    "check_record",
    "report_lines",
]
