"""The raw scans in the recording: every point (``full``), the thinning rule (``thin``, the
default), or none; the mode stored in the recording. Read back from the .rrd."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from batch_fixtures import rrd_properties
from replay_fixtures import rrd_entity_rows, rrd_points, sim_drive

from blueprints import paths
from replay.cli import build_parser
from replay.engine import ReplayConfig, run_replay
from replay.raw_mode import DEFAULT_RAW, POINT_STEP, RAW_MODES, SCAN_STEP, kept_points, raw_rule, raw_steps
from replay.reader import iter_scans
from replay.rerun_log import RerunLogger, open_recording


def test_the_rule_in_numbers() -> None:
    assert DEFAULT_RAW == "thin" and (SCAN_STEP, POINT_STEP) == (2, 5)
    assert [kept_points(0, n, "thin") for n in (0, 1, 4, 5, 6, 10, 26_601)] == [0, 1, 1, 1, 2, 2, 5321]
    assert [kept_points(k, 100, "thin") for k in range(5)] == [20, 0, 20, 0, 20]
    assert [kept_points(k, 26_601, "full") for k in range(3)] == [26_601] * 3
    assert [kept_points(k, 26_601, "none") for k in range(3)] == [0] * 3
    assert kept_points(0, 26_601, "thin") == np.arange(26_601)[::POINT_STEP].size
    assert {m: raw_steps(m) for m in RAW_MODES} == {"thin": (2, 5), "full": (1, 1), "none": (0, 0)}
    assert raw_rule("thin") == "every 2nd scan, every 5th point of it (ceil(n / 5) of n)"
    with pytest.raises(ValueError, match="raw mode"):
        raw_steps("half")


def test_the_cli_defaults_to_thin() -> None:
    parser = build_parser(["replay", "d.mcap"])
    assert parser.parse_args(["replay", "d.mcap"]).raw == "thin"
    assert parser.parse_args(["replay", "d.mcap", "--raw", "full"]).raw == "full"
    with pytest.raises(SystemExit):
        parser.parse_args(["replay", "d.mcap", "--raw", "half"])


def _replay(drive: Path, rrd: Path, raw: str | None) -> tuple[int, int]:
    kw = {} if raw is None else {"raw": raw}
    logger = RerunLogger(open_recording(rrd=rrd), **kw)
    out = run_replay(drive, ReplayConfig(workers=0), logger)
    logger.close()
    return out.stats.scans, out.stats.points


@pytest.mark.slow
def test_each_mode_logs_its_share_of_every_scan(sim_cache: Path, tmp_path: Path) -> None:
    drive = sim_drive(sim_cache, "site2")
    decoded = [s.points for s in iter_scans(drive)]
    n_decoded = sum(p.shape[0] for p in decoded)
    for mode in (None, "full", "none"):
        rrd = tmp_path / f"{mode}.rrd"
        scans, points = _replay(drive, rrd, mode)
        assert (scans, points) == (len(decoded), n_decoded)
        name = mode or DEFAULT_RAW
        rows, instances, _ = rrd_entity_rows(rrd, paths.LIDAR_SCAN)
        want = sum(kept_points(k, p.shape[0], name) for k, p in enumerate(decoded))
        assert instances == want, name
        assert rows == {"none": 0, "full": scans, "thin": -(-scans // SCAN_STEP)}[name], name
        if name == "full":
            assert instances == n_decoded
        if name == "thin":  # the very points the rule keeps, scan by scan, in order
            assert 0 < want < n_decoded / (SCAN_STEP * POINT_STEP - 1)
            got = rrd_points(rrd, paths.LIDAR_SCAN)
            kept = decoded[::SCAN_STEP]
            assert len(got) == len(kept)
            for row, p in zip(got, kept, strict=True):
                np.testing.assert_array_equal(row.positions, p[::POINT_STEP].astype(np.float32))
                assert row.colors.size == row.positions.shape[0]
        prop = rrd_properties(rrd)["raw_scans"]
        assert prop["mode"] == name and prop["rule"] == raw_rule(name)
        assert (prop["points_decoded"], prop["points_logged"]) == (n_decoded, want)
