"""Replay says what the drive's time lacks; the INS gap threshold is an option with its default shown."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from replay_fixtures import PCAPS, drive_from_pcap, need

from recorder.devicetime import NO_INS_NOTE
from replay.cli import build_parser
from replay.engine import ReplayConfig, run_replay
from replay.options import replay_config as _config
from replay.reader import ReplayInputError


def test_ins_max_gap_is_an_option_with_its_default_shown() -> None:
    parser = build_parser()
    args = parser.parse_args(["replay", "d.mcap", "--ins-max-gap", "0.5"])
    assert _config(args).ins_max_gap_s == 0.5
    assert _config(parser.parse_args(["replay", "d.mcap"])).ins_max_gap_s == 0.2
    replay_help = subprocess.run(
        [sys.executable, "-m", "replay", "replay", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
    ).stdout
    assert "--ins-max-gap S" in replay_help and "(default 0.2)" in " ".join(replay_help.split())
    with pytest.raises(ReplayInputError, match="--ins-max-gap"):
        ReplayConfig(ins_max_gap_s=0.0)


def test_a_capture_without_ins_replays_its_scans_and_says_why_there_are_no_trees(tmp_path: Path) -> None:
    drive = drive_from_pcap(need(PCAPS["veloview_0x21"]), tmp_path / "d.mcap")
    out = run_replay(drive, ReplayConfig(workers=0))
    assert out.stats.scans == 51 and out.stats.trees_found == 0
    assert NO_INS_NOTE in out.stats.time_notes
    unlocked = [n for n in out.stats.time_notes if n.startswith("VLP-16 clock not GPS-locked")]
    assert len(unlocked) == 1 and "PPS ABSENT" in unlocked[0]


def test_the_recorders_warnings_are_a_replay_note(tmp_path: Path) -> None:
    from recorder import logformat as lf
    from recorder.writer import DriveWriter
    from replay.source import DriveSource
    from replay.timebase import read_anchors

    out = tmp_path / "drive.mcap"
    with DriveWriter(out) as w:
        for k in range(3):
            w.write_status(k + 1, lf.RecorderStatus(k + 1, warnings=(f"ins silent {k + 1} s",)))
    assert read_anchors(DriveSource.open(out).file)[1] == ("ins silent 1 s (3 s)",)
    notes = DriveSource.open(out).times().notes
    assert "the recorder warned while recording: ins silent 1 s (3 s)" in notes
