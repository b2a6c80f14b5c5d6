"""write_drive: the simulated bytes go through the recorder's writer untouched, with the truth."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from recorder import logformat as lf
from recorder.reading import open_drive
from recorder.sim import GroundTruth, SimConfig, SimulatedDrive, write_drive
from recorder.sim.cli import register, run_simulate


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[SimConfig, Path]:
    cfg = SimConfig(site="site2", duration_s=1.5, seed=4)
    path = write_drive(cfg, tmp_path_factory.mktemp("sim") / "drive.mcap")
    return cfg, path


def test_every_packet_is_recorded_byte_identical(recorded: tuple[SimConfig, Path]) -> None:
    cfg, path = recorded
    sd = SimulatedDrive(cfg)
    lidar = [e.payload for e in sd.lidar_events()]
    position = [e.payload for e in sd.position_events()]
    ins = [e.payload for e in sd.ins_events()]
    with open_drive(path) as drive:
        got_lidar: list[bytes] = []
        got_position: list[bytes] = []
        got_ins: list[bytes] = []
        n_solutions = 0
        for msg in drive.messages():
            if msg.topic == lf.TOPIC_VELODYNE_PACKETS:
                got_lidar += lf.decode_velodyne_scan(msg.data).packets
            elif msg.topic == lf.TOPIC_VELODYNE_POSITION:
                got_position.append(lf.decode_raw_packet(msg.data).data)
            elif msg.topic == lf.TOPIC_INS_RAW:
                raw = lf.decode_raw_packet(msg.data)
                assert raw.protocol == "inertiallabs"
                got_ins.append(raw.data)
            elif msg.topic == lf.TOPIC_INS_SOLUTION:
                n_solutions += 1
    assert got_lidar == lidar
    assert got_position == position
    assert got_ins == ins
    assert n_solutions == len(ins)


def test_truth_is_in_the_file(recorded: tuple[SimConfig, Path]) -> None:
    cfg, path = recorded
    with open_drive(path) as drive:
        meta = drive.metadata()
        poses = [lf.decode_pose_stamped(m.data) for m in drive.messages([lf.TOPIC_TRUTH_POSE])]
    assert SimConfig.from_metadata(meta[lf.METADATA_SIMULATION]) == cfg
    assert float(meta[lf.METADATA_SIMULATION]["tree_spacing_m"]) == 1.40
    truth = GroundTruth.from_metadata(meta[lf.METADATA_TRUTH])
    stamps = np.array([p.stamp_ns for p in poses])
    assert np.diff(stamps).max() <= 10_000_000  # at least 100 Hz
    assert stamps[0] <= truth.t_start_s * 1e9 and stamps[-1] >= truth.t_end_s * 1e9 - 1
    rot, pos = truth.body_poses(stamps * 1e-9)
    np.testing.assert_allclose(np.array([p.translation for p in poses]), pos, atol=1e-6)  # float64 s at 1.6e9
    np.testing.assert_allclose(np.array([p.rotation for p in poses]), rot, atol=1e-9)
    mount = np.array(__import__("json").loads(meta[lf.METADATA_MOUNT][lf.KEY_BASE_LINK_T_VELODYNE]))
    np.testing.assert_allclose(mount, cfg.body_T_lidar.as_matrix())


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_cli_writes_a_drive_and_rejects_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli.mcap"
    args = _parse(["simulate", "--site", "flat", "--duration", "0.5", "--seed", "2", "--out", str(out)])
    assert args.func(args) == 0
    assert out.stat().st_size > 100_000
    bad = _parse(["simulate", "--duration", "1", "--rpm", "100", "--out", str(out)])
    assert run_simulate(bad) == 2
    assert "rpm 100" in capsys.readouterr().err
    assert run_simulate(_parse(["simulate", "--duration", "1"])) == 2
    bad_target = _parse(["simulate", "--duration", "0.2", "--stream-lidar", "tcp://x"])
    assert run_simulate(bad_target) == 2
    assert "udp://HOST:PORT" in capsys.readouterr().err
    unwritable = _parse(
        ["simulate", "--duration", "0.2", "--out", str(tmp_path / "no" / "such" / "dir.mcap")]
    )
    assert run_simulate(unwritable) == 2
    assert "cannot write" in capsys.readouterr().err


def test_same_config_writes_the_same_file(tmp_path: Path) -> None:
    cfg = SimConfig(site="site3", duration_s=0.5, seed=6)
    a = write_drive(cfg, tmp_path / "a.mcap").read_bytes()
    b = write_drive(cfg, tmp_path / "b.mcap").read_bytes()
    assert a == b
    c = write_drive(cfg.with_(seed=7), tmp_path / "c.mcap").read_bytes()
    assert c != a
    with open_drive(tmp_path / "a.mcap") as drive:
        recording = drive.metadata()[lf.METADATA_RECORDING]
    assert recording[lf.KEY_SOURCE] == "simulation"
    assert recording[lf.KEY_CREATED_UTC] == "2021-05-20T14:30:00+00:00"  # the simulated start


def test_cli_clock_and_noise_options() -> None:
    from recorder.sim import ClockConfig
    from recorder.sim.cli import EXACT_SENSORS, config_from_args

    assert config_from_args(_parse(["simulate"])) == SimConfig(site="site3", duration_s=20.0, seed=0)
    args = _parse(["simulate", "--lidar-clock-offset", "1430", "--host-offset", "-0.25", "--no-noise"])
    cfg = config_from_args(args)
    assert cfg.clock == ClockConfig(lidar_pps_locked=False, lidar_offset_s=1430.0, host_offset_s=-0.25)
    assert cfg.noise == EXACT_SENSORS
    assert EXACT_SENSORS.range_noise_m == EXACT_SENSORS.rtk_error_m == EXACT_SENSORS.dropout_rate == 0.0
