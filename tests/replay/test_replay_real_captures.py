"""The real VLP-16 captures replay: every point velodyne-decoder finds lands in the .rrd."""

from __future__ import annotations

from pathlib import Path

import pytest
from replay_fixtures import (
    NEBULA_BAG,
    PCAPS,
    bag_scans,
    decoder_point_count,
    drive_from_bag,
    drive_from_pcap,
    drive_from_pcap_raw,
    need,
    pcap_packets,
    rrd_entity_rows,
)

from blueprints import paths
from replay.engine import ReplayConfig, run_replay
from replay.rerun_log import RerunLogger, open_recording

pytestmark = pytest.mark.realdata

# Exact counts of the captures (data packets; points velodyne-decoder decodes from them).
EXPECTED = {
    "example": (84, None),
    "vlp16_0x21": (84, 19579),
    "veloview_0x21": (1902, 700400),
}


def _replay_to_rrd(drive: Path, rrd: Path, **kw: object) -> tuple[int, int]:
    logger = RerunLogger(open_recording(rrd=rrd), raw="full")
    out = run_replay(drive, ReplayConfig(workers=0, **kw), logger)  # type: ignore[arg-type]
    logger.close()
    return out.stats.scans, out.stats.points


@pytest.mark.parametrize("name", sorted(PCAPS))
def test_pcap_capture_replays_every_point(name: str, tmp_path: Path) -> None:
    pcap = need(PCAPS[name])
    packets = [(s, p) for s, p in pcap_packets(pcap) if len(p) == 1206]
    n_packets, n_points = EXPECTED[name]
    assert len(packets) == n_packets
    early_firmware = packets[0][1][1205] == 0x21
    own = decoder_point_count(packets, relabel_vlp16=early_firmware)
    if n_points is not None:
        assert own == n_points
    drive = drive_from_pcap(pcap, tmp_path / f"{name}.mcap")
    rrd = tmp_path / f"{name}.rrd"
    scans, points = _replay_to_rrd(drive, rrd)
    assert points == own
    rows, instances, timelines = rrd_entity_rows(rrd, paths.LIDAR_SCAN)
    assert rows == scans
    assert instances == own
    assert {paths.TIMELINE_CLOCK, paths.TIMELINE_SCAN} <= timelines


@pytest.mark.parametrize("model", [None, "VLP16"])
def test_early_firmware_never_fails_without_metadata(model: str | None, tmp_path: Path) -> None:
    """No model in the file: detected from the packet spacing, or forced; never refused."""
    pcap = need(PCAPS["vlp16_0x21"])
    drive = drive_from_pcap_raw(pcap, tmp_path / "d.mcap")
    out = run_replay(drive, ReplayConfig(workers=0, lidar_model=model))
    assert out.stats.points == EXPECTED["vlp16_0x21"][1]


def test_nebula_dual_return_bag_replays(tmp_path: Path) -> None:
    bag = need(NEBULA_BAG)
    scans = bag_scans(bag)
    assert len(scans) == 4 and sum(len(p) for _, _, p in scans) == 603
    own = decoder_point_count(
        [(s / 1e9, p) for _, stamps, pk in scans for s, p in zip(stamps, pk, strict=True)],
        relabel_vlp16=False,
    )
    drive = drive_from_bag(bag, tmp_path / "nebula.mcap")
    rrd = tmp_path / "nebula.rrd"
    n_scans, points = _replay_to_rrd(drive, rrd)
    assert n_scans == 4
    assert points == own
    assert rrd_entity_rows(rrd, paths.LIDAR_SCAN)[1] == own
