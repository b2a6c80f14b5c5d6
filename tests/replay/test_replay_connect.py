"""``canopycorr replay --connect URL`` streams to a running Rerun receiver (headless, on 127.0.0.1)."""

from __future__ import annotations

import socket
import subprocess
import time
from pathlib import Path

import pytest
import rerun.chunk as rc
import rerun_cli
from replay_fixtures import PCAPS, drive_from_pcap, need

from blueprints import paths
from replay.cli import EXIT_OK, main

RERUN_BINARY = Path(rerun_cli.__file__).with_name("rerun")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for_port(port: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise TimeoutError(f"rerun receiver did not listen on 127.0.0.1:{port}")


@pytest.mark.realdata
@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the receiver is read while running
def test_replay_connects_to_a_receiver(tmp_path: Path) -> None:
    if not RERUN_BINARY.exists():
        pytest.skip("the rerun viewer binary is not installed")
    drive = drive_from_pcap(need(PCAPS["vlp16_0x21"]), tmp_path / "d.mcap")
    port, saved = _free_port(), tmp_path / "received.rrd"
    # The real binary, not the Python wrapper, so stopping it stops the receiver.
    server = subprocess.Popen(
        [str(RERUN_BINARY), "--port", str(port), "--save", str(saved)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        _wait_for_port(port)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        assert main(["replay", str(drive), "--connect", url, "--quiet", "--raw", "full"]) == EXIT_OK
        deadline = time.monotonic() + 20.0
        points = 0
        while time.monotonic() < deadline and points < 19579:
            time.sleep(0.3)
            points = 0
            if saved.exists():
                try:
                    for ch in rc.RrdReader(str(saved)).stream().filter(content=paths.LIDAR_SCAN).to_chunks():
                        if ch.entity_path == paths.LIDAR_SCAN and not ch.is_static:  # size, colour
                            points += len(ch.to_record_batch().column("Points3D:positions").flatten())
                except (OSError, ValueError, RuntimeError):
                    points = 0  # the receiver is still writing
        assert points == 19579
    finally:
        server.terminate()
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
