"""The simulator streamed into a live recording session over loopback UDP: one helper for the tests
that record a simulated drive live (the twin comparison, the live view)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from recorder.sim.stream import follow_stderr, follow_stdout
from recorder.sources.endpoints import parse_endpoint
from recorder.sources.session import RecordConfig

REPO_ROOT = Path(__file__).resolve().parents[2]


def loopback_config(out: Path) -> RecordConfig:
    """A recording of LiDAR, position and INS on free loopback UDP ports."""
    any_port = "udp://127.0.0.1:0"
    return RecordConfig(
        out, lidar=parse_endpoint(any_port), position=parse_endpoint(any_port), ins=parse_endpoint(any_port)
    )


@dataclass
class StreamingSimulator:
    """``canopycorr simulate --rate 1 --stream-...`` into a session's ports, its stderr followed."""

    process: subprocess.Popen[str]
    err_lines: list[str] = field(default_factory=list)
    out_lines: list[str] = field(default_factory=list)
    started: threading.Event = field(default_factory=threading.Event)
    reader: threading.Thread | None = None
    out_reader: threading.Thread | None = None

    @classmethod
    def start(cls, session: object, site: str, seconds: float, seed: int) -> StreamingSimulator:
        lidar, position, ins = session.lidar, session.position, session.ins  # type: ignore[attr-defined]
        cmd = [
            sys.executable, "-m", "replay", "simulate", "--site", site, "--duration", str(seconds),
            "--seed", str(seed), "--rate", "1",
            "--stream-lidar", f"udp://127.0.0.1:{lidar.port}",
            "--stream-position", f"udp://127.0.0.1:{position.port}",
            "--stream-ins", f"udp://127.0.0.1:{ins.udp_port}",
        ]  # fmt: skip
        env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        sim = cls(proc)
        sim.reader = threading.Thread(
            target=follow_stderr, args=(proc, sim.err_lines, sim.started), daemon=True
        )
        sim.reader.start()
        sim.out_reader = threading.Thread(target=follow_stdout, args=(proc, sim.out_lines), daemon=True)
        sim.out_reader.start()
        return sim

    def finish(self, timeout_s: float) -> str:
        """Wait for the simulator; its stdout (the sent counts and the pacing line)."""
        self.process.wait(timeout=timeout_s)
        for reader in (self.reader, self.out_reader):
            if reader is not None:
                reader.join(timeout=10)
        return "".join(self.out_lines)

    @property
    def stderr(self) -> str:
        return "".join(self.err_lines)

    def kill(self) -> None:
        """End the simulator if it still runs (for a ``finally``)."""
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(timeout=10)


def sent_lidar_packets(out: str) -> int | None:
    """The LiDAR packets the simulator reports sent, from its stdout."""
    sent = re.search(r"sent \{'lidar': (\d+)", out)
    return int(sent.group(1)) if sent is not None else None


def wait_for_lidar(session: object, packets: int, timeout_s: float = 10.0) -> None:
    """Let the receivers take in the last datagrams (bounded)."""
    deadline = time.monotonic() + timeout_s
    while session.lidar.received < packets and time.monotonic() < deadline:  # type: ignore[attr-defined]
        time.sleep(0.05)


@dataclass(frozen=True)
class StreamedDrive:
    """What the simulator reported: its stdout (counts, pacing) and the LiDAR packets sent."""

    out: str
    sent_lidar: int


def record_streamed_drive(
    session: object,
    site: str,
    seconds: float,
    seed: int,
    *,
    meanwhile: Callable[[], object] | None = None,
    on_first_packet: Callable[[], object] | None = None,
) -> StreamedDrive:
    """Run ``session`` (in a thread) while the simulator streams a drive into it; then stop it.

    ``meanwhile`` runs while the simulator precomputes its drive, ``on_first_packet`` as streaming
    starts (e.g. load the cores). The simulator must end cleanly and every LiDAR packet it sent be
    received; the simulator and the session are ended whatever fails.
    """
    runner = threading.Thread(target=session.run)  # type: ignore[attr-defined]
    runner.start()
    sim = None
    try:
        sim = StreamingSimulator.start(session, site, seconds, seed)
        if meanwhile is not None:
            meanwhile()
        assert sim.started.wait(timeout=120), sim.stderr
        if on_first_packet is not None:
            on_first_packet()
        out = sim.finish(timeout_s=seconds + 60)
        assert sim.process.returncode == 0, sim.stderr
        sent = sent_lidar_packets(out)
        assert sent is not None, out
        wait_for_lidar(session, sent)
        time.sleep(0.2)
    finally:
        if sim is not None:
            sim.kill()
        session.stop()  # type: ignore[attr-defined]
        runner.join(timeout=60)
    assert not runner.is_alive()
    return StreamedDrive(out, sent)
