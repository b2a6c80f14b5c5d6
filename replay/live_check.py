"""Checking a live correction: a loopback receiver for its datagrams, and the comparison of what it
sent with the offline twin of the recorded drive (``replay --prescription-out``).

Live, the pose at a nozzle's arrival is *predicted* from the newest INS samples and the arrival
from the speed; offline, both come from the recorded track. :func:`compare_with_twin` pairs the
live prescriptions with the twin's (same slice, distance and model) and counts the sections whose
rate is the same.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from recorder import logformat as lf
from recorder.reading import open_drive
from replay.config import ReplayConfig
from replay.engine import run_replay
from replay.prescribe import PrescriptionConfig
from replay.prescription_run import prescription_stage
from replay.prescription_sender import parse_datagram
from replay.source import DriveSource


class PrescriptionReceiver:
    """A UDP socket on 127.0.0.1 collecting datagrams (host receive time, bytes) in a thread."""

    def __init__(self) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.settimeout(0.1)
        self.port = int(self._sock.getsockname()[1])
        self.datagrams: list[tuple[int, bytes]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="prescription-receiver", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"udp://127.0.0.1:{self.port}"

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self.datagrams.append((time.time_ns(), data))

    def close(self, linger_s: float = 0.3) -> list[lf.PrescriptionMsg]:
        """Take in what is still on its way (``linger_s``), stop, and decode everything received."""
        time.sleep(linger_s)
        self._stop.set()
        self._thread.join(timeout=5)
        self._sock.close()
        return [parse_datagram(d) for _, d in self.datagrams]


def recorded_prescriptions(drive: str | Path) -> list[lf.PrescriptionMsg]:
    """The drive's ``/prescription`` messages, in log order."""
    with open_drive(drive) as d:
        return [lf.decode_prescription(m.data) for m in d.messages([lf.TOPIC_PRESCRIPTION])]


@dataclass(frozen=True)
class TwinMatch:
    """Live prescriptions against the offline twin's: paired, unpaired, sections with equal rates."""

    live: int
    paired: int
    live_only: int  # no twin, though their arrival lies inside the recorded INS
    after_ins: int  # no twin: the nozzle reaches them past the drive's last INS sample (the twin cannot say)
    sections: int
    sections_equal: int

    @property
    def equal_share(self) -> float:
        return self.sections_equal / self.sections if self.sections else float("nan")

    def line(self) -> str:
        return (
            f"offline twin: {self.paired} of {self.live} live prescriptions paired ({self.live_only} "
            f"without a twin, {self.after_ins} arriving after the last INS sample), "
            f"{self.sections_equal} of {self.sections} sections at the same rate "
            f"({100 * self.equal_share:.1f} %)"
        )


def compare_with_twin(
    live: Sequence[lf.PrescriptionMsg], drive: str | Path, config: PrescriptionConfig
) -> TwinMatch:
    """Run the offline twin on ``drive`` (``config``'s slices, sections, table, distances and
    models) and pair it with the live prescriptions."""
    source = DriveSource.open(drive)
    replay = ReplayConfig(distances_m=config.distances_m, workers=0, trees=False)
    stage = prescription_stage(source, replay, config)
    out = run_replay(source, replay, stages=[stage])
    track_m = float(out.timeline.distance_m[-1]) if out.timeline is not None else 0.0
    twin = {(round(p.row_start_m, 9), p.distance_m, p.model): p for p in stage.prescriptions}
    paired = sections = equal = after = 0
    for msg in live:
        p = twin.get((round(msg.row_start_m, 9), msg.distance_m, msg.model))
        if p is None:
            after += msg.row_start_m + msg.distance_m > track_m
            continue
        paired += 1
        sections += len(msg.rate_pct)
        equal += sum(a == s.rate_pct for a, s in zip(msg.rate_pct, p.sections, strict=True))
    return TwinMatch(len(live), paired, len(live) - paired - after, after, sections, equal)


__all__ = ["PrescriptionReceiver", "TwinMatch", "compare_with_twin", "recorded_prescriptions"]
