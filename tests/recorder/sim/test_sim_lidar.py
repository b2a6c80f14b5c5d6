"""Simulated VLP-16 packets: byte layout and timing per the sensor notes, decoded by velodyne-decoder
onto the true surfaces, per-firing times, return modes, same seed same bytes."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import velodyne_decoder as vd

from recorder.sim import NoiseConfig, SimConfig, SimulatedDrive
from recorder.sim.lidar import (
    DATA_PACKET_SIZE,
    FIRING_S,
    PACKET_DTYPE,
    SEQUENCE_S,
)
from recorder.sim.raycast import GROUND, LEAF, TRUNK
from recorder.sim.world import VOXEL_M

EXACT = NoiseConfig(range_noise_m=0.0, dropout_rate=0.0, reflectivity_noise=0.0)


def _config(**kw: object) -> SimConfig:
    base: dict = dict(site="site3", duration_s=5.0, seed=5, grass_height_m=0.0, noise=EXACT)
    base.update(kw)
    return SimConfig(**base)


@pytest.fixture(scope="module")
def drive() -> SimulatedDrive:
    return SimulatedDrive(_config())


def _window(drive: SimulatedDrive, t0: float, t1: float) -> tuple[int, int]:
    lidar = drive.lidar
    return int((t0 - lidar.t_first) / lidar.period_s), int((t1 - lidar.t_first) / lidar.period_s)


@pytest.mark.parametrize(
    ("rpm", "mode"), [(300, "strongest"), (600, "last"), (1200, "strongest"), (600, "dual")]
)
def test_packet_layout_timing_and_azimuth_step(rpm: float, mode: str) -> None:
    sd = SimulatedDrive(_config(rpm=rpm, return_mode=mode, duration_s=1.0))
    _tp, pk = sd.lidar.packets(0, 200)
    raw = pk.tobytes()
    assert PACKET_DTYPE.itemsize == DATA_PACKET_SIZE == 1206 and len(raw) == 200 * 1206
    b = np.frombuffer(raw, np.uint8).reshape(200, 1206)
    assert np.all(b[:, 0:1200:100] == 0xFF) and np.all(b[:, 1:1200:100] == 0xEE)
    assert np.all(b[:, 1204] == {"strongest": 0x37, "last": 0x38, "dual": 0x39}[mode])
    assert np.all(b[:, 1205] == 0x22)
    period_us = (12 if mode == "dual" else 24) * 55.296
    toh = pk["timestamp"].astype(np.int64)
    assert set(np.diff(toh).tolist()) <= {int(np.floor(period_us)), int(np.ceil(period_us))}
    assert np.diff(toh).mean() == pytest.approx(period_us, abs=0.01)
    az = pk["blocks"]["azimuth"].astype(np.int64)
    if mode == "dual":
        assert np.array_equal(az[:, 0::2], az[:, 1::2])  # block pairs share the azimuth
        az = az[:, 0::2]
    step = np.diff(az.reshape(-1)) % 36000
    expected = rpm * 6.0 * 2 * SEQUENCE_S * 100  # 0.01 deg per two firing sequences
    assert np.all(np.abs(step - expected) <= 1.0)
    assert np.all(az < 36000)


def _decode(packets: np.ndarray, times: np.ndarray) -> list[tuple[float, np.ndarray]]:
    dec = vd.StreamDecoder(vd.Config(model=vd.Model.VLP16))
    raw = packets.tobytes()
    out = []
    for k, t in enumerate(times):
        r = dec.decode(float(t), raw[k * 1206 : (k + 1) * 1206])
        if r is not None:
            out.append((r[0].device, np.asarray(r[1], dtype=np.float64)))
    r = dec.finish()
    if r is not None:
        out.append((r[0].device, np.asarray(r[1], dtype=np.float64)))
    return out


def test_decoded_points_lie_on_the_true_surfaces(drive: SimulatedDrive) -> None:
    p0, p1 = _window(drive, 3.0, 3.45)
    tp, pk = drive.lidar.packets(p0, p1)
    truth = drive.truth
    clouds = _decode(pk, truth.t_start_s + tp)  # receive stamps near the true time resolve the hour
    pts = np.concatenate([c for _, c in clouds])
    t = np.concatenate([stamp + c[:, 4] for stamp, c in clouds])
    # every non-zero distance becomes exactly one decoded point
    n_returns = int(np.count_nonzero(pk["blocks"]["channels"]["distance"]))
    assert len(pts) == n_returns
    rot, pos = truth.lidar_poses(t)
    row = truth.world_to_row(np.einsum("nij,nj->ni", rot, pts[:, :3]) + pos)
    near = np.linalg.norm(pts[:, :3], axis=1) <= 10.0
    row = row[near]
    orchard, terrain = drive.orchard, drive.drive.terrain
    on_ground = np.abs(row[:, 2] - terrain.height_at(row[:, 0], row[:, 1])) < 0.02
    cyl = orchard.cylinders
    radial = np.abs(np.hypot(row[:, 0:1] - cyl.s, row[:, 1:2] - cyl.lat) - cyl.radius)
    on_cylinder = (radial < 0.02).any(axis=1)
    in_leaves = np.zeros(len(row), bool)
    for grid in (orchard.target_leaves, orchard.neighbour_leaves):
        for dx in (-0.02, 0.0, 0.02):
            for dz in (-0.02, 0.0, 0.02):
                for dl in (-0.02, 0.0, 0.02):
                    in_leaves |= grid.occupied(row[:, 0] + dx, row[:, 1] + dl, row[:, 2] + dz)
    on_wire = np.zeros(len(row), bool)
    for grid in (orchard.target_leaves, orchard.neighbour_leaves):
        above = row[:, 2] - grid.ground_at(row[:, 0])
        for h in drive.config.wire_heights_m:
            on_wire |= np.hypot(row[:, 1] - grid.l_row, above - h) < 0.02
    on_surface = on_ground | on_cylinder | in_leaves | on_wire
    assert on_surface.all(), f"{int((~on_surface).sum())} of {len(row)} points off every true surface"
    assert on_ground.sum() > 5000 and in_leaves.sum() > 2000 and on_cylinder.sum() > 50


def test_each_firing_has_its_own_time_and_pose(drive: SimulatedDrive) -> None:
    p0, p1 = _window(drive, 3.0, 3.25)
    tp, pk = drive.lidar.packets(p0, p1)
    _, _, t_fire, _ = drive.lidar.rays(p0, p1)
    dist = pk["blocks"]["channels"]["distance"].reshape(len(tp), 24, 16)
    ours = np.sort(t_fire[dist > 0])
    t0 = drive.truth.t_start_s
    clouds = _decode(pk, t0 + tp)
    theirs = np.sort(np.concatenate([stamp + c[:, 4] for stamp, c in clouds]))
    # the decoder's per-point time is each firing's true time (TOH counts whole microseconds)
    assert len(ours) == len(theirs)
    np.testing.assert_allclose(theirs - t0 - ours, 0.0, atol=1.5e-6)
    # per-laser spacing of 2.304 us inside a sequence
    np.testing.assert_allclose(np.diff(t_fire[0, 0]), FIRING_S, rtol=1e-9)


def test_material_mix_and_partial_returns(drive: SimulatedDrive) -> None:
    p0, p1 = _window(drive, 3.0, 3.2)
    o, d, _, _ = drive.lidar.rays(p0, p1)
    from recorder.sim.raycast import cast

    hits = cast(drive.orchard, o.reshape(-1, 3), d.reshape(-1, 3), np.random.default_rng(0), 100.0)
    mats = np.bincount(hits.m1, minlength=6)
    assert mats[GROUND] > 0 and mats[LEAF] > 0 and mats[TRUNK] > 0
    leaf = hits.m1 == LEAF
    second = np.isfinite(hits.t2)
    assert second.sum() > 0 and np.all(leaf[second])  # only leaves let a beam partly through
    assert np.all(hits.t2[second] >= hits.t1[second] + 0.6 - 1e-9)
    # foliage has gaps: some beams cross a crown's voxels without stopping
    assert 0.05 < leaf.mean() < 0.5
    assert VOXEL_M == 0.04


def test_dual_return_blocks(drive: SimulatedDrive) -> None:
    sd = SimulatedDrive(_config(return_mode="dual"))
    p0, p1 = _window(sd, 3.0, 3.2)
    _, pk = sd.lidar.packets(p0, p1)
    dist = pk["blocks"]["channels"]["distance"].astype(np.int64)
    last, other = dist[:, 0::2], dist[:, 1::2]
    both = (last > 0) & (other > 0)
    assert np.all(last[both] >= other[both])  # the even block holds the last return
    assert np.count_nonzero(both & (last > other)) > 100  # real second returns through leaves
    # velodyne-decoder reads them as dual-return packets: strongest, last and both labels
    tp = sd.lidar.packets(p0, p1)[0]
    clouds = _decode(pk, sd.truth.t_start_s + tp)
    labels = set(np.concatenate([c[:, 7] for _, c in clouds]).astype(int).tolist())
    assert labels == {1, 2, 3}


def test_dual_blocks_hold_last_and_first_returns() -> None:
    """Even block = last return; odd block = strongest, or the second strongest when the last is
    the strongest: with two returns that is the first return either way (checked against the ray
    cast that made the packets)."""
    from recorder.sim.raycast import REFLECTIVITY, cast_components

    sd = SimulatedDrive(_config(return_mode="dual"))
    p0, p1 = _window(sd, 3.0, 3.2)
    _, pk = sd.lidar.packets(p0, p1)
    o3, d3, _, _ = sd.lidar.ray_components(p0, p1)
    cfg = sd.config
    hits = cast_components(sd.orchard, o3, d3, np.random.default_rng([cfg.seed, 42, p0]), 100.0, group=16)

    def raw(t: np.ndarray) -> np.ndarray:
        ok = np.isfinite(t) & (t >= cfg.min_range_m) & (t <= cfg.max_range_m)
        return np.where(ok, np.round(np.where(ok, t, 0.0) / 0.002), 0).reshape(-1, 6, 32)

    two = np.isfinite(hits.t2)
    dist = pk["blocks"]["channels"]["distance"].astype(np.int64)
    np.testing.assert_array_equal(dist[:, 0::2], raw(np.where(two, hits.t2, hits.t1)))
    np.testing.assert_array_equal(dist[:, 1::2], raw(hits.t1))
    refl = np.zeros(8)
    for mat, value in REFLECTIVITY.items():
        refl[mat] = value
    last_strongest = two & (refl[hits.m2] * hits.e2 > refl[hits.m1] * hits.e1)
    assert last_strongest.sum() > 50 and (two & ~last_strongest).sum() > 50  # both cases occur


def test_same_seed_same_bytes_different_seed_different_bytes() -> None:
    def digest(seed: int) -> str:
        sd = SimulatedDrive(_config(seed=seed, duration_s=3.5, noise=NoiseConfig()))
        p0, p1 = _window(sd, 3.0, 3.1)
        return hashlib.sha256(sd.lidar.packets(p0, p1)[1].tobytes()).hexdigest()

    assert digest(11) == digest(11)
    assert digest(11) != digest(12)


def test_range_quantisation_and_limits(drive: SimulatedDrive) -> None:
    p0, p1 = _window(drive, 3.0, 3.1)
    _, pk = drive.lidar.packets(p0, p1)
    raw = pk["blocks"]["channels"]["distance"].astype(np.int64)
    r = raw[raw > 0] * 0.002
    assert r.min() >= drive.config.min_range_m - 0.002 and r.max() <= drive.config.max_range_m
    refl = pk["blocks"]["channels"]["reflectivity"]
    assert np.all((refl > 0) == (raw > 0))


def test_decoded_leaf_points_land_on_the_truth_canopy(drive: SimulatedDrive) -> None:
    """The truth API against the emitted stream: a point decoded at time t, moved into the world by
    the true LiDAR pose at t, lies on the world canopy (``canopy_points_world``: leaf-voxel centres,
    so within the 4 cm voxel's half-diagonal plus the 2 mm range and 0.01 deg azimuth steps)."""
    from scipy.spatial import cKDTree

    truth, orchard = drive.truth, drive.orchard
    p0, p1 = _window(drive, 3.0, 3.45)
    tp, pk = drive.lidar.packets(p0, p1)
    clouds = _decode(pk, truth.t_start_s + tp)
    pts = np.concatenate([c[:, :3] for _, c in clouds])
    t = np.concatenate([stamp + c[:, 4] for stamp, c in clouds])
    present = [tree.tree_id for tree in truth.trees if tree.present][:8]
    canopy = cKDTree(np.concatenate([truth.canopy_points_world(i) for i in present]))
    grid, cyl = orchard.target_leaves, orchard.cylinders

    def leaf_distances(shift_s: float) -> np.ndarray:
        rot, pos = truth.lidar_poses(t + shift_s)
        world = np.einsum("nij,nj->ni", rot, pts) + pos
        row = truth.world_to_row(world)
        above = row[:, 2] - grid.ground_at(row[:, 0])
        off_trunks = (np.abs(np.hypot(row[:, :1] - cyl.s, row[:, 1:2] - cyl.lat) - cyl.radius) > 0.02).all(1)
        wires = drive.config.wire_heights_m
        off_wires = np.all([np.hypot(row[:, 1] - grid.l_row, above - h) > 0.02 for h in wires], axis=0)
        crown = (np.abs(row[:, 1] - grid.l_row) < 0.8) & (above > 0.9) & (np.linalg.norm(pts, axis=1) < 10)
        dist, _ = canopy.query(world[crown & off_trunks & off_wires])
        return np.asarray(dist)

    dist = leaf_distances(0.0)
    assert len(dist) > 3000
    assert dist.max() < 0.04
    assert np.mean(leaf_distances(0.05) < 0.04) < 0.9  # 6 cm of travel off: clearly not on it
