"""The ``canopycorr`` command is light to start and says the same things the same way."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from replay.cli import NO_OUTPUT_WARNING, build_parser, main

REPO_ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("rerun", "polars", "scipy", "shapely", "pyarrow", "velodyne_decoder")


def test_building_the_parser_imports_no_heavy_library() -> None:
    code = (
        "import sys, replay.cli as c; c.build_parser(); c.build_parser(['replay', '--help']); "
        f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == ""


def test_the_parser_choices_are_the_owners() -> None:
    from canopycorr.correction import MODEL_NAMES
    from recorder import cli
    from recorder import logformat as lf
    from recorder.imports.pcap import MODELS
    from recorder.writer import COMPRESSIONS

    assert cli.LIDAR_MODELS == MODELS
    assert cli.INS_PROTOCOLS == lf.INS_PROTOCOLS
    assert list(cli.COMPRESSIONS) == sorted(COMPRESSIONS)
    args = build_parser().parse_args(["replay", "d.mcap", "--model", "all"])
    assert args.model == tuple(MODEL_NAMES)


def test_version_and_defaults_in_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib.metadata import version

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"canopycorr {version('canopycorr')}"
    with pytest.raises(SystemExit):
        main(["record", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "INS byte protocol (default: inertiallabs)" in text
    assert "MCAP chunk compression (default: zstd)" in text
    with pytest.raises(SystemExit):
        main(["replay", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "sensor-to-nozzle distances, metres, each in (0, 20] (default: 2.44,4.88,7.32)" in text
    assert "(default: rigid)" in text


def test_import_says_lidar_model_and_still_takes_model(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    new = parser.parse_args(["import", "--pcap", "c.pcap", "--out", "o.mcap", "--lidar-model", "VLP16"])
    old = parser.parse_args(["import", "--pcap", "c.pcap", "--out", "o.mcap", "--model", "VLP16"])
    assert new.lidar_model == old.lidar_model == "VLP16"
    assert "--model is deprecated: use --lidar-model" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parser.parse_args(["import", "--help"])
    assert "--model" not in capsys.readouterr().out.replace("--lidar-model", "")


def test_replay_without_an_output_warns_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from recorder.records import InsSolution
    from recorder.writer import DriveWriter

    drive = tmp_path / "ins.mcap"
    with DriveWriter(drive) as w:  # an INS-only drive: replays in an instant
        for i in range(100):
            t = 10**18 + i * 20_000_000
            w.write_ins_solution(t, InsSolution(t, 0.0, 1.0, 136.0, 39.9, -77.2, 200.0))
    assert main(["replay", str(drive), "--quiet", "--workers", "0"]) == 0
    assert capsys.readouterr().err.strip().splitlines() == [NO_OUTPUT_WARNING]
    assert (
        main(["replay", str(drive), "--quiet", "--workers", "0", "--summary", str(tmp_path / "s.json")]) == 0
    )
    assert capsys.readouterr().err.strip() == ""
