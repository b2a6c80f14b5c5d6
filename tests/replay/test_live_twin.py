"""A live recording on a loaded host replays like its simulated twin.

The simulator streams a short drive over loopback UDP (the real ``canopycorr simulate`` process)
into the in-process live recorder while two busy loops hold both cores; the live file's replay
must give the trees of the simulator's own file of the same drive, on device time (the drive's
GPS time, not the host's clock), with the same values. The 30 s judgement at 1x is
``python -m benchmarks live_twin``.
"""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from live_stream import loopback_config, record_streamed_drive

from recorder.sim import SimConfig, write_drive
from recorder.sources.session import RecordingSession
from replay.engine import ReplayConfig, run_replay
from replay.results import epoch_seconds, results_table

SITE, SEED, SECONDS = "site2", 4, 6.0
BUSY_LOOP = "while True: pass"


class BusyCores:
    """Processes that spin on the CPU from :meth:`start`; :meth:`stop` ends them (the fixture too)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self) -> None:
        self.procs = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(self.n)]

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
        for p in self.procs:
            p.wait(timeout=10)


@pytest.fixture
def busy_cores() -> Iterator[BusyCores]:
    """Both cores loaded (once started), as on a field laptop running a viewer; always ended."""
    busy = BusyCores(2)
    try:
        yield busy
    finally:
        busy.stop()


def _replay(path: Path, spacing_m: float):
    config = ReplayConfig(models=("rigid",), distances_m=(2.44,), workers=0, nominal_spacing_m=spacing_m)
    out = run_replay(path, config)
    return results_table(out.outcomes), out.stats


def test_a_live_recording_on_a_loaded_host_replays_like_its_simulated_twin(tmp_path, busy_cores):
    config = SimConfig(site=SITE, duration_s=SECONDS, seed=SEED)
    live = tmp_path / "live.mcap"
    session = RecordingSession(loopback_config(live))
    assert session.lidar is not None and session.position is not None and session.ins is not None
    twin = tmp_path / "sim.mcap"
    # the drive is precomputed unloaded (the twin meanwhile); the cores are busy from the first packet on
    streamed = record_streamed_drive(
        session,
        SITE,
        SECONDS,
        SEED,
        meanwhile=lambda: write_drive(config, twin),
        on_first_packet=busy_cores.start,
    )
    out, sent = streamed.out, streamed.sent_lidar
    busy_cores.stop()  # loaded while streaming and recording; the replays need no load
    paced = re.search(r"in ([\d.]+) s \(drive ([\d.]+) s", out)
    assert paced is not None, out
    assert float(paced.group(1)) < float(paced.group(2)) + 1.0  # real time under load
    assert session.lidar.received == sent
    assert session.lidar.kernel_dropped == 0 and session.position.kernel_dropped == 0

    spacing = config.spacing_m
    want, want_stats = _replay(twin, spacing)
    got, got_stats = _replay(live, spacing)
    assert want.height >= 2 and got_stats.trees_processed == want_stats.trees_processed
    assert got["tree_id"].to_list() == want["tree_id"].to_list()
    t_ref = epoch_seconds(got)["t_ref"].to_numpy()  # UTC datetimes in the table, seconds here
    assert np.all(np.abs(t_ref - epoch_seconds(want)["t_ref"].to_numpy()) < 1e-3)
    start_s = config.start_utc_ns / 1e9  # device time: the drive's GPS time, not the host's clock
    assert np.all((t_ref > start_s) & (t_ref < start_s + SECONDS))
    for col in ("d_roll_deg", "d_pitch_deg", "d_yaw_deg"):
        assert np.abs(got[col].to_numpy() - want[col].to_numpy()).max() < 0.05, col
    for col in ("mean_abs_dx_m", "mean_abs_dy_m", "mean_abs_dz_m"):
        assert np.abs(got[col].to_numpy() - want[col].to_numpy()).max() < 0.005, col
