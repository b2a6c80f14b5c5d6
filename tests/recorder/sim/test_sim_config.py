"""SimConfig: validation with named fields, metadata round trip."""

from __future__ import annotations

import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from recorder.sim import ClockConfig, NoiseConfig, SimConfig, SimConfigError


@settings(max_examples=30, deadline=None)
@given(
    site=st.sampled_from(["flat", "site1", "site2", "site3"]),
    seed=st.integers(0, 2**31),
    rpm=st.floats(300, 1200),
    mode=st.sampled_from(["strongest", "last", "dual"]),
    protocol=st.sampled_from(["inertiallabs", "nmea"]),
    spacing=st.none() | st.floats(0.8, 3.0),
    offset=st.floats(-1800, 1800),
    bias=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
)
def test_metadata_round_trip(site, seed, rpm, mode, protocol, spacing, offset, bias) -> None:  # type: ignore[no-untyped-def]
    cfg = SimConfig(
        site=site, seed=seed, rpm=rpm, return_mode=mode, ins_protocol=protocol, tree_spacing_m=spacing,
        clock=ClockConfig(lidar_pps_locked=False, lidar_offset_s=offset),
        noise=NoiseConfig(attitude_bias_deg=bias),
        terrain_targets=((0.0, 1.0, 2.0, 3.0), (5.0, 2.0, 3.0, 4.0)),
    )  # fmt: skip
    meta = cfg.to_metadata()
    assert all(isinstance(v, str) for v in meta.values())
    assert SimConfig.from_metadata(meta) == cfg


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("site", "moon", "site 'moon'"),
        ("rpm", 1500.0, "rpm 1500.0 outside 300..1200"),
        ("return_mode", "first", "return_mode 'first'"),
        ("ins_rate_hz", 400.0, "ins_rate_hz 400.0"),
        ("duration_s", 0.0, "duration_s 0.0"),
        ("ins_protocol", "ubx", "ins_protocol 'ubx'"),
        ("seed", -1, "seed -1 must be >= 0"),
        ("tree_spacing_m", 0.0, "tree_spacing_m 0.0 must be >= 0.3"),
        ("speed_variation_kmh", 4.5, "speed_variation_kmh 4.5 outside [0, speed_kmh)"),
        ("pole_every_trees", 0, "pole_every_trees 0 must be >= 1"),
        ("max_range_m", 200.0, "max_range_m <= 131.07"),
        ("distances_m", (), "distances_m () must be one or more"),
        ("lidar_height_m", float("nan"), "lidar_height_m nan must be > 0"),
    ],
)
def test_invalid_values_name_the_field(field: str, value: object, message: str) -> None:
    with pytest.raises(SimConfigError, match=re.escape(message)):
        SimConfig(**{field: value})  # type: ignore[arg-type]


def test_invalid_clock_and_noise_values_name_the_field() -> None:
    with pytest.raises(SimConfigError, match=re.escape("ClockConfig: ins_jitter_s -0.1 must be >= 0")):
        ClockConfig(ins_jitter_s=-0.1)
    with pytest.raises(SimConfigError, match=r"NoiseConfig: dropout_rate 1.0 outside \[0, 1\)"):
        NoiseConfig(dropout_rate=1.0)
    with pytest.raises(SimConfigError, match=re.escape("NoiseConfig: range_noise_m -0.01 must be >= 0")):
        NoiseConfig(range_noise_m=-0.01)
    with pytest.raises(SimConfigError, match="ClockConfig: leap_seconds"):
        SimConfig.from_json('{"clock": {"leap_seconds": -1}}')


def test_from_metadata_rejects_unknown_or_missing_keys() -> None:
    with pytest.raises(SimConfigError, match="no 'config' key"):
        SimConfig.from_metadata({"site": "flat"})
    with pytest.raises(SimConfigError, match=r"unknown keys \['warp'\]"):
        SimConfig.from_json('{"warp": 9}')


def test_site_spacing() -> None:
    assert SimConfig(site="site2").spacing_m == 1.40
    assert SimConfig(site="site1").spacing_m == 1.22
    assert SimConfig(site="site1", tree_spacing_m=1.5).spacing_m == 1.5


def test_mount_round_trip() -> None:
    from canopycorr.frames import BODY_FRAME, LIDAR_FRAME, Transform, rot_z, study_mount

    assert SimConfig().mount.name == study_mount().name
    assert (SimConfig().mount.rotation == study_mount().rotation).all()
    other = Transform(BODY_FRAME, LIDAR_FRAME, rot_z(0.3) @ study_mount().rotation, [0.1, 0.0, 0.05])
    cfg = SimConfig().with_mount(other)
    assert abs(cfg.mount.rotation - other.rotation).max() < 1e-15
    assert SimConfig.from_metadata(cfg.to_metadata()) == cfg


def test_bad_terrain_targets_are_named() -> None:
    from recorder.sim import SimulatedDrive

    with pytest.raises(SimConfigError, match="terrain_targets"):
        SimulatedDrive(SimConfig(terrain_targets=((1.0, 0.0, 0.0, 136.0), (2.0, 0.0, 0.0, 136.0))))
