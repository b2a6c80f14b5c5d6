"""Metadata records of every recorder source: software version, configuration, sensor, mount, site."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from canopycorr.frames import study_mount
from recorder import logformat as lf
from recorder.imports.pcap import import_pcap
from recorder.imports.rosbag import import_rosbag
from recorder.reading import open_drive
from recorder.sources.endpoints import parse_endpoint
from recorder.sources.session import RecordConfig, RecordingSession
from recorder.writer import software_version

STUDY_DISTANCES = [2.44, 4.88, 7.32]


def records(path: Path) -> dict[str, dict[str, str]]:
    with open_drive(path) as d:
        return d.metadata()


def check_common(md: dict[str, dict[str, str]], source: str, site: str) -> dict[str, object]:
    """The records every drive has; returns the decoded configuration."""
    rec = md[lf.METADATA_RECORDING]
    assert rec[lf.KEY_LOG_FORMAT_VERSION] == lf.LOG_FORMAT_VERSION
    assert rec[lf.KEY_SOFTWARE_VERSION] == software_version() != ""
    assert rec[lf.KEY_SOURCE] == source and rec[lf.KEY_SITE] == site
    assert rec[lf.KEY_CREATED_UTC].endswith("+00:00")
    assert md[lf.METADATA_LIDAR][lf.KEY_FRAME_ID] == "velodyne"
    config = json.loads(rec[lf.KEY_CONFIG])
    assert isinstance(config, dict)
    return config


def test_live_recording_writes_the_effective_configuration(tmp_path):
    mount = study_mount(height_m=0.25)  # not the default: the record must carry the one in use
    cfg = RecordConfig(
        tmp_path / "live.mcap",
        lidar=parse_endpoint("udp://127.0.0.1:0"),
        ins=parse_endpoint("udp://127.0.0.1:0"),
        ins_protocol=lf.PROTOCOL_NMEA,
        duration_s=0.2,
        site="site2",
        nozzle_distances_m=(1.5, 3.0),
        mount=mount,
    )
    RecordingSession(cfg).run()
    md = records(cfg.out)
    config = check_common(md, "live", "site2")
    assert config == json.loads(json.dumps(cfg.as_dict()))
    assert config["ins_protocol"] == "nmea" and config["nozzle_distances_m"] == [1.5, 3.0]
    assert md[lf.METADATA_LIDAR][lf.KEY_MODEL] == "VLP16"
    ins = md[lf.METADATA_INS]
    assert ins[lf.KEY_PROTOCOL] == "nmea" and ins[lf.KEY_ATTITUDE_CONVENTION] == lf.ATTITUDE_CONVENTION
    mount_rec = md[lf.METADATA_MOUNT]
    np.testing.assert_array_equal(json.loads(mount_rec[lf.KEY_BASE_LINK_T_VELODYNE]), mount.as_matrix())
    assert json.loads(mount_rec[lf.KEY_NOZZLE_DISTANCES_M]) == [1.5, 3.0]
    assert lf.METADATA_CLOSE in md


def test_lidar_only_recording_has_no_ins_record(tmp_path):
    cfg = RecordConfig(tmp_path / "l.mcap", lidar=parse_endpoint("udp://127.0.0.1:0"), duration_s=0.1)
    RecordingSession(cfg).run()
    md = records(cfg.out)
    check_common(md, "live", "")
    assert lf.METADATA_INS not in md and lf.METADATA_MOUNT in md


def test_pcap_import_records_model_decision_mount_and_site(tmp_path, rust_vlp16_pcap):
    out = tmp_path / "p.mcap"
    import_pcap(rust_vlp16_pcap, out, site="site1")
    md = records(out)
    config = check_common(md, "pcap", "site1")
    assert config["pcap"] == rust_vlp16_pcap.name and config["model"] is None
    lidar = md[lf.METADATA_LIDAR]
    assert (lidar[lf.KEY_MODEL], lidar[lf.KEY_PRODUCT_ID], lidar[lf.KEY_RETURN_MODE]) == (
        "VLP16",
        "0x21",
        "strongest",
    )
    assert lidar[lf.KEY_MODEL_SOURCE].startswith("packet interval")
    assert lf.METADATA_INS not in md  # no --ins-csv
    mount_rec = md[lf.METADATA_MOUNT]
    np.testing.assert_array_equal(
        json.loads(mount_rec[lf.KEY_BASE_LINK_T_VELODYNE]), study_mount().as_matrix()
    )
    assert json.loads(mount_rec[lf.KEY_NOZZLE_DISTANCES_M]) == STUDY_DISTANCES


def test_rosbag_import_records_its_source_and_mount(tmp_path, nebula_bag):
    out = tmp_path / "b.mcap"
    import_rosbag(nebula_bag, out, site="lab")
    md = records(out)
    config = check_common(md, "rosbag", "lab")
    assert config["topics"] == {"/velodyne_packets": lf.SCHEMA_VELODYNE_SCAN}
    assert md[lf.METADATA_LIDAR][lf.KEY_MODEL] == "VLP16"
    assert lf.METADATA_INS not in md  # the bag holds no Imu or NavSatFix
    assert json.loads(md[lf.METADATA_MOUNT][lf.KEY_NOZZLE_DISTANCES_M]) == STUDY_DISTANCES
