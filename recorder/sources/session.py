"""A live recording session: sources in threads, one writer loop, stats once a second, clean stop.

Receive threads only stamp and enqueue; the session loop validates, writes through
:class:`~recorder.writer.DriveWriter`, writes ``/recorder/stats`` and the field state
``/recorder/status`` (:mod:`recorder.fieldstatus`) once a second and shows a status line. Observers
(:mod:`recorder.sources.observer`, e.g. a live viewer) get each data packet, solution and second.
It stops on :meth:`RecordingSession.stop` (Ctrl-C / SIGTERM in the CLI) or after ``duration_s``,
drains what was received, and closes the file cleanly.
"""

from __future__ import annotations

import queue
import shutil
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TextIO

from canopycorr.frames import Transform, study_mount
from canopycorr.timeline import STUDY_DISTANCES_M
from recorder import logformat as lf
from recorder import metadata as md
from recorder.clock import HostClock
from recorder.fieldstatus import (
    STATUS_LINE_MAX,
    STATUS_LINE_WIDTH,
    FieldStatusTracker,
    one_line,
    one_line_fit,
    status_text,
)
from recorder.records import InsSolution
from recorder.sources.endpoints import Endpoint
from recorder.sources.ins import InsReader
from recorder.sources.observer import SessionObserver, StatusSnapshot
from recorder.sources.udp import DEFAULT_RCVBUF, UdpReceiver
from recorder.writer import DEVICE_INS, DEVICE_LIDAR, DriveWriter

STREAM_LIDAR = "lidar"
STREAM_POSITION = "position"
STREAM_INS = "ins"
_LIDAR, _POSITION, _INS_RAW, _INS_SOL, _WAKE, _PRESCRIPTION = range(6)
#: Put into the queue by :meth:`RecordingSession.stop`: the writer loop wakes at once. A timed
#: ``SimpleQueue.get`` alone can wait forever once a signal interrupted it past its deadline
#: (CPython recomputes a negative timeout as "no timeout"), so a stop must never rely on it.
_WAKE_ITEM = (_WAKE, 0, None)


@dataclass(frozen=True)
class RecordConfig:
    """Everything a live recording needs; written to the file as the effective configuration."""

    out: Path
    lidar: Endpoint | None = None
    position: Endpoint | None = None
    ins: Endpoint | None = None
    ins_protocol: str = lf.PROTOCOL_INERTIALLABS
    duration_s: float | None = None
    compression: str = "zstd"
    flush_interval_s: float = 1.0
    rcvbuf: int = DEFAULT_RCVBUF
    model: str = "VLP16"
    site: str = ""
    nozzle_distances_m: tuple[float, ...] = STUDY_DISTANCES_M
    mount: Transform = field(default_factory=study_mount)

    def as_dict(self) -> dict[str, object]:
        """The effective configuration, as written into ``canopycorr.recording`` (``config``)."""
        return {
            "out": str(self.out),
            "lidar": self.lidar.url if self.lidar else None,
            "position": self.position.url if self.position else None,
            "ins": self.ins.url if self.ins else None,
            "ins_protocol": self.ins_protocol,
            "duration_s": self.duration_s,
            "compression": self.compression,
            "flush_interval_s": self.flush_interval_s,
            "rcvbuf": self.rcvbuf,
            "model": self.model,
            "site": self.site,
            "nozzle_distances_m": list(self.nozzle_distances_m),
        }

    def metadata(self) -> dict[str, dict[str, str]]:
        """The drive's metadata records (:mod:`recorder.metadata`)."""
        return md.drive_records(
            md.recording_record(md.SOURCE_LIVE, self.as_dict(), site=self.site),
            md.lidar_record(self.model),
            ins=md.ins_record(self.ins_protocol) if self.ins is not None else None,
            mount=self.mount,
            distances_m=self.nozzle_distances_m,
        )


@dataclass
class _Counters:
    written: int = 0
    malformed: int = 0
    last_received: int = 0
    rate_hz: float = 0.0


@dataclass(frozen=True)
class SessionReport:
    """How a session ended."""

    path: Path
    seconds: float
    stats: lf.RecorderStats
    write_errors: int
    last_error: str | None
    notes: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, object]:
        return {"path": str(self.path), "seconds": self.seconds, "stats": asdict(self.stats)}


class RecordingSession:
    """Binds the sources at construction (so ports are known), records in :meth:`run`."""

    def __init__(
        self,
        config: RecordConfig,
        *,
        clock: HostClock | None = None,
        status: TextIO | None = None,
        observers: Sequence[SessionObserver] = (),
    ):
        if config.duration_s is not None and not config.duration_s > 0:
            raise ValueError(f"duration {config.duration_s} s: give a positive number of seconds (or none)")
        self.config = config
        self.clock = clock or HostClock()
        self._status = status
        self._observers: list[SessionObserver] = list(observers)
        self._notes: list[str] = []
        self._queue: queue.SimpleQueue[tuple[int, int, object]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._counters = {STREAM_LIDAR: _Counters(), STREAM_POSITION: _Counters(), STREAM_INS: _Counters()}
        self.lidar: UdpReceiver | None = None
        self.position: UdpReceiver | None = None
        self.ins: InsReader | None = None
        put = self._queue.put
        try:
            if config.lidar is not None:
                self.lidar = UdpReceiver(
                    STREAM_LIDAR,
                    config.lidar,
                    lambda t, d: put((_LIDAR, t, d)),
                    self.clock,
                    rcvbuf=config.rcvbuf,
                )
            if config.position is not None:
                self.position = UdpReceiver(
                    STREAM_POSITION, config.position, lambda t, d: put((_POSITION, t, d)), self.clock
                )
            if config.ins is not None:
                self.ins = InsReader(
                    config.ins,
                    config.ins_protocol,
                    lambda t, d: put((_INS_RAW, t, d)),
                    lambda t, s: put((_INS_SOL, t, s)),
                    self.clock,
                )
        except Exception:
            self._close_sources()
            raise
        try:
            self.writer = DriveWriter(
                config.out,
                metadata=config.metadata(),
                compression=config.compression,
                flush_interval_s=config.flush_interval_s,
            )
        except Exception:
            self._close_sources()  # e.g. an unwritable output: release the bound ports
            raise
        self._start_ns = 0
        self.prescriptions_written = 0
        self.submitted_late = 0
        self.last_stats: lf.RecorderStats | None = None
        self.last_status: lf.RecorderStatus | None = None
        self._field = self._new_field(time.monotonic())

    def _new_field(self, start_mono: float) -> FieldStatusTracker:
        streams = tuple(
            n
            for n, src in (
                (STREAM_LIDAR, self.lidar),
                (STREAM_POSITION, self.position),
                (STREAM_INS, self.ins),
            )
            if src
        )
        protocol = self.config.ins_protocol if self.ins is not None else None
        return FieldStatusTracker(self.config.out, streams, protocol, start_mono)

    def add_observer(self, observer: SessionObserver) -> None:
        """Hand every data packet, solution and second also to ``observer`` (before :meth:`run`)."""
        self._observers.append(observer)

    def _detach(self, observer: SessionObserver, error: Exception) -> None:
        """An observer that raised: no longer called; the recording goes on (said in the report)."""
        if observer in self._observers:
            self._observers.remove(observer)
            name = getattr(observer, "label", "live view")
            self._notes.append(f"{name} stopped: {type(error).__name__}: {error}")

    def submit(self, message: lf.PrescriptionMsg) -> None:
        """Have the writer loop write ``message`` (``/prescription``, log time its ``sent_ns``).

        For live consumers (the live correction): thread-safe and never blocking (one put into
        the session's unbounded queue). Messages submitted until the observers' ``on_end`` hooks
        have returned are written; later ones are counted in :attr:`submitted_late`.
        """
        if self.writer.closed:
            self.submitted_late += 1
            return
        self._queue.put((_PRESCRIPTION, message.sent_ns, message))

    def written(self, stream: str) -> int:
        """Messages of ``stream`` (``lidar``, ``position``, ``ins``) written so far."""
        return self._counters[stream].written

    @property
    def backlog(self) -> int:
        """Received items not yet written (the queue between receive threads and the writer)."""
        return self._queue.qsize()

    # --- control -----------------------------------------------------------------------------------
    def stop(self) -> None:
        """Ask :meth:`run` to finish and wake it now (safe from a signal handler or another thread:
        ``SimpleQueue.put`` is reentrant)."""
        self._stop.set()
        self._queue.put(_WAKE_ITEM)

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def _close_sources(self) -> None:
        for src in (self.lidar, self.position, self.ins):
            if src is not None:
                src.stop()

    # --- the loop ----------------------------------------------------------------------------------
    def _drain(self, block_s: float) -> int:
        w = self.writer
        c_lidar = self._counters[STREAM_LIDAR]
        c_pos = self._counters[STREAM_POSITION]
        c_ins = self._counters[STREAM_INS]
        get = self._queue.get_nowait
        field = self._field
        observers = self._observers
        n = 0
        try:
            item = self._queue.get(timeout=block_s) if block_s > 0 else get()
        except queue.Empty:
            return 0
        while True:
            kind, t, payload = item
            n += kind != _WAKE  # a wake-up item only ends the wait
            if kind == _WAKE:
                pass
            elif kind in (_LIDAR, _POSITION):
                assert isinstance(payload, bytes)
                lidar = kind == _LIDAR
                counter = c_lidar if lidar else c_pos
                protocol = lf.PROTOCOL_VLP16_DATA if lidar else lf.PROTOCOL_VLP16_POSITION
                outcome = w.write_vlp16(protocol, t, payload)
                if outcome == "written":
                    counter.written += 1
                    if not lidar:
                        field.on_position(payload)
                        for o in observers:
                            hook = getattr(o, "on_position_packet", None)  # optional
                            if hook is not None:
                                try:
                                    hook(t, payload)
                                except Exception as e:
                                    self._detach(o, e)
                    elif observers:
                        for o in observers:
                            try:
                                o.on_lidar_packet(t, payload)
                            except Exception as e:
                                self._detach(o, e)
                elif outcome == "malformed":
                    counter.malformed += 1
            elif kind == _PRESCRIPTION:
                assert isinstance(payload, lf.PrescriptionMsg)
                if w.write_prescription(t, payload):
                    self.prescriptions_written += 1
            elif kind == _INS_RAW:
                assert isinstance(payload, bytes)
                w.write_ins_raw(t, payload, self.config.ins_protocol)
                field.on_ins_raw(payload)
            else:
                assert isinstance(payload, InsSolution)
                if w.write_ins_solution(t, payload):
                    c_ins.written += 1
                field.on_solution(payload)
                for o in observers:
                    try:
                        o.on_ins_solution(t, payload)
                    except Exception as e:
                        self._detach(o, e)
            try:
                item = get()
            except queue.Empty:
                return n

    def stats(self, now_ns: int, dt_s: float) -> lf.RecorderStats:
        """The ``/recorder/stats`` message for now (rates over the last ``dt_s``)."""
        offsets = self.writer.clock_offsets()
        streams = []
        for name, src in ((STREAM_LIDAR, self.lidar), (STREAM_POSITION, self.position)):
            if src is None:
                continue
            c = self._counters[name]
            received = src.received
            if dt_s > 0:
                c.rate_hz = (received - c.last_received) / dt_s
            c.last_received = received
            off = offsets.get(DEVICE_LIDAR) if name == STREAM_LIDAR else None
            streams.append(
                lf.StreamStats(
                    name,
                    received=received,
                    written=c.written,
                    malformed=c.malformed,
                    dropped=src.kernel_dropped,
                    rate_hz=c.rate_hz,
                    offset_valid=off is not None,
                    clock_offset_s=off.offset_s if off else 0.0,
                    clock_offset_jitter_s=off.jitter_s if off else 0.0,
                )
            )
        if self.ins is not None:
            c = self._counters[STREAM_INS]
            received = self.ins.solutions
            if dt_s > 0:
                c.rate_hz = (received - c.last_received) / dt_s
            c.last_received = received
            off = offsets.get(DEVICE_INS)
            streams.append(
                lf.StreamStats(
                    STREAM_INS,
                    received=received,
                    written=c.written,
                    malformed=self.ins.rejected,
                    dropped=0,
                    disconnects=self.ins.disconnects,
                    rate_hz=c.rate_hz,
                    offset_valid=off is not None,
                    clock_offset_s=off.offset_s if off else 0.0,
                    clock_offset_jitter_s=off.jitter_s if off else 0.0,
                )
            )
        return lf.RecorderStats(
            stamp_ns=now_ns,
            uptime_s=(now_ns - self._start_ns) / 1e9,
            bytes_written=self.writer.bytes_written,
            rotations_written=self.writer.rotations_written,
            write_errors=self.writer.write_errors,
            streams=tuple(streams),
        )

    def status_line(
        self, s: lf.RecorderStats, status: lf.RecorderStatus | None = None, extra: Sequence[str] = ()
    ) -> str:
        """One line, most important first (a cut drops the tail): uptime, warnings, write errors, the
        field state, per-stream rates (drops, malformed, disconnects when any; clock offsets), the file."""
        parts = [f"WRITE ERRORS {s.write_errors}" if s.write_errors else ""]
        if status is not None:
            parts.append(status_text(status))
        for ss in s.streams:
            text = f"{ss.name} {ss.rate_hz:.0f}/s"
            for label, n in (("drop", ss.dropped), ("bad", ss.malformed), ("disc", ss.disconnects)):
                text += f" {label} {n}" if n else ""
            text += f" off {1e3 * ss.clock_offset_s:+.1f}ms" if ss.offset_valid else ""
            parts.append(text)
        parts.append(f"rot {s.rotations_written} {s.bytes_written / 1e6:.1f} MB")
        parts.extend(extra)  # the observers' own counters (e.g. the live correction's)
        warnings = status.warnings if status is not None else ()
        return one_line(f"{s.uptime_s:7.1f} s", warnings, parts, width=STATUS_LINE_MAX)

    def run(self) -> SessionReport:
        """Record until :meth:`stop` or the configured duration; close the file; report."""
        self._start_ns = self.clock.now_ns()
        start_mono = time.monotonic()
        self._field = self._new_field(start_mono)
        for src in (self.lidar, self.position, self.ins):
            if src is not None:
                src.start()
        last_stats_mono = start_mono
        deadline = start_mono + self.config.duration_s if self.config.duration_s else None
        timer = None
        if self.config.duration_s:  # the duration wakes the loop like any other stop
            timer = threading.Timer(self.config.duration_s, self.stop)
            timer.daemon = True
            timer.start()
        try:
            while not self._stop.is_set():
                self._drain(0.05)
                now_mono = time.monotonic()
                now_ns = self.clock.now_ns()
                self.writer.tick(now_ns)
                if now_mono - last_stats_mono >= 1.0:
                    self._emit_stats(now_ns, now_mono - last_stats_mono)
                    last_stats_mono = now_mono
                if deadline is not None and now_mono >= deadline:
                    break
        finally:
            if timer is not None:
                timer.cancel()
            self._close_sources()
            while self._drain(0.0):
                pass
            self._end_observers()
            while self._drain(0.0):
                pass
            now_mono = time.monotonic()
            final = self._emit_stats(self.clock.now_ns(), now_mono - last_stats_mono)
            self.writer.close()
            if self._status is not None:
                self._status.write("\n")
                self._status.flush()
        notes = list(self._notes)
        if self.ins is not None and self.ins.last_error:
            notes.append(self.ins.last_error)
        return SessionReport(
            self.config.out,
            time.monotonic() - start_mono,
            final,
            self.writer.write_errors,
            self.writer.last_error,
            tuple(notes),
        )

    def _end_observers(self) -> None:
        """The sources are closed and drained: each observer's optional ``on_end`` finishes its
        work (bounded by the observer) and may still :meth:`submit` messages, written after it."""
        for o in list(self._observers):
            hook = getattr(o, "on_end", None)
            if hook is None:
                continue
            try:
                hook()
            except Exception as e:
                self._detach(o, e)

    def _emit_stats(self, now_ns: int, dt_s: float) -> lf.RecorderStats:
        s = self.stats(now_ns, dt_s)
        self.writer.write_stats(now_ns, s)
        received = {}
        for name, src in ((STREAM_LIDAR, self.lidar), (STREAM_POSITION, self.position)):
            if src is not None:
                received[name] = src.received
        if self.ins is not None:
            received[STREAM_INS] = self.ins.chunks
        status = self._field.status(now_ns, time.monotonic(), received, self.writer.bytes_written)
        self.writer.write_status(now_ns, status)
        self.last_stats, self.last_status = s, status
        if self._status is not None:
            width = shutil.get_terminal_size((STATUS_LINE_WIDTH + 1, 24)).columns - 1
            extra = [part() for o in self._observers if (part := getattr(o, "status_part", None))]
            self._status.write("\r" + one_line_fit(self.status_line(s, status, extra), width))
            self._status.flush()
        snapshot = StatusSnapshot(s, status)
        for o in list(self._observers):
            try:
                o.on_status(snapshot)
            except Exception as e:
                self._detach(o, e)
        return s


def default_status_stream() -> TextIO | None:
    """stderr when it is a terminal (the live status line), else nothing."""
    return sys.stderr if sys.stderr.isatty() else None
