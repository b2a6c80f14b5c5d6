"""Play a simulated drive as live sensors: UDP datagrams on loopback and/or a pseudo-terminal.

Each event goes out at its host receive time relative to the first one, divided by ``rate`` (1 =
real time, 20 = twenty times faster, 0 = as fast as possible), paced by deadline so a busy host
catches up instead of drifting behind. LiDAR data and position packets go
to UDP targets; the INS to UDP or to a pseudo-terminal (``pty``) whose slave end a recorder opens
like a serial port. The pty is raw (no newline translation), so binary frames pass untouched; when
nobody reads it, bytes that do not fit its buffer are dropped and counted, as on a real UART.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
import tty
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from urllib.parse import urlparse

from recorder.errors import RecorderError
from recorder.sim.drive import KIND_INS, KIND_LIDAR, KIND_POSITION, SensorEvent

PTY = "pty"


class StreamTargetError(RecorderError):
    """A stream target that is neither ``udp://HOST:PORT`` nor ``pty``."""


def parse_udp(url: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` -> (host, port)."""
    parsed = urlparse(url)
    if parsed.scheme != "udp" or not parsed.hostname or parsed.port is None:
        raise StreamTargetError(f"stream target {url!r}: expected udp://HOST:PORT or pty")
    return parsed.hostname, parsed.port


class UdpTarget:
    """Sends each payload as one datagram."""

    def __init__(self, url: str) -> None:
        self.address = parse_udp(url)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
        self.name = url

    def send(self, payload: bytes) -> bool:
        """False when the datagram could not go out (nobody listening yet, buffers full)."""
        try:
            self._sock.sendto(payload, self.address)
        except OSError:  # ECONNREFUSED from an earlier datagram to a closed port, ENOBUFS
            return False
        return True

    def close(self) -> None:
        self._sock.close()


class PtyTarget:
    """A pseudo-terminal: writes go to the master, a reader opens :attr:`name` (the slave)."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.name = os.ttyname(self._slave)
        self.dropped_bytes = 0

    def send(self, payload: bytes) -> bool:
        view = memoryview(payload)
        while view:
            try:
                n = os.write(self._master, view)
            except BlockingIOError:
                self.dropped_bytes += len(view)
                return False
            view = view[n:]
        return True

    def close(self) -> None:
        os.close(self._master)
        os.close(self._slave)


Target = UdpTarget | PtyTarget


def open_target(spec: str) -> Target:
    """``udp://HOST:PORT`` or ``pty``."""
    return PtyTarget() if spec == PTY else UdpTarget(spec)


#: The line (on stderr) that says the first packet is going out now.
START_LINE = "streaming starts"

#: Falling further behind the schedule than this (s) is warned about, once per lapse.
BEHIND_WARN_S = 0.1


@dataclass
class StreamReport:
    """What was sent, how long it took, and how far the sender fell behind its schedule."""

    sent: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    drive_s: float = 0.0
    max_lag_s: float = 0.0
    stopped: bool = False


def stream_events(
    events: Iterable[SensorEvent],
    targets: dict[str, Target],
    *,
    rate: float = 1.0,
    status: Callable[[str], None] | None = None,
    warn: Callable[[str], None] | None = None,
    stop: threading.Event | None = None,
) -> StreamReport:
    """Send ``events`` to ``targets`` (keyed by event kind) on their host-time schedule.

    Paced by deadline: each pass sends every event that is due, then waits for the next one, so a
    late wake-up (a busy host) is caught up at once, never accumulated one sleep per packet. The
    wait is on ``stop``, which wakes it at once when set (Ctrl-C, SIGTERM). ``rate`` 0 sends
    without pacing. A lag beyond :data:`BEHIND_WARN_S` is reported through ``warn`` once per lapse.
    """
    report = StreamReport()
    stop = stop or threading.Event()
    t_wall0 = time.monotonic()
    host0: int | None = None
    last_status = t_wall0
    behind = False
    for ev in events:
        if stop.is_set():
            report.stopped = True
            break
        target = targets.get(ev.kind)
        if target is None:
            continue
        if host0 is None:
            host0 = ev.host_time_ns
        drive_s = (ev.host_time_ns - host0) * 1e-9
        if rate > 0:
            due = t_wall0 + drive_s / rate
            now = time.monotonic()
            if due > now:
                behind = False
                if stop.wait(due - now):
                    report.stopped = True
                    break
            else:
                lag = now - due
                report.max_lag_s = max(report.max_lag_s, lag)
                if lag > BEHIND_WARN_S and not behind:
                    behind = True
                    if warn is not None:
                        warn(
                            f"streaming {lag * 1e3:.0f} ms behind real time at t={drive_s:.1f} s (busy host)"
                        )
        ok = target.send(ev.payload)
        counts = report.sent if ok else report.dropped
        counts[ev.kind] = counts.get(ev.kind, 0) + 1
        report.drive_s = drive_s
        if status is not None:
            now = time.monotonic()
            if now - last_status >= 1.0:
                last_status = now
                status(
                    f"t={drive_s:7.1f} s  lidar {report.sent.get(KIND_LIDAR, 0)}  "
                    f"position {report.sent.get(KIND_POSITION, 0)}  ins {report.sent.get(KIND_INS, 0)}"
                )
    report.wall_s = time.monotonic() - t_wall0
    return report


def status_line(text: str) -> None:
    """A live status line on stderr."""
    sys.stderr.write("\r" + text)
    sys.stderr.flush()


def follow_stderr(proc: subprocess.Popen[str], lines: list[str], started: threading.Event) -> None:
    """Collect a ``canopycorr simulate`` process's stderr into ``lines``; set ``started`` at its
    :data:`START_LINE` (or when it ends), so a supervisor starts its recorder or load then."""
    assert proc.stderr is not None
    for line in proc.stderr:
        lines.append(line)
        if START_LINE in line:
            started.set()
    started.set()


def follow_stdout(proc: subprocess.Popen[str], lines: list[str]) -> None:
    """Collect a process's stdout into ``lines``, beside :func:`follow_stderr` (``communicate()``
    would close the stderr that one is reading)."""
    assert proc.stdout is not None
    lines.extend(proc.stdout)
