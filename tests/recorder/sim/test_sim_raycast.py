"""Ray casting invariants: ground hits lie on the height field, trunk hits on the trunk surface."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from recorder.sim import SimConfig, SimulatedDrive
from recorder.sim.raycast import GROUND, TRUNK, cast


@pytest.fixture(scope="module")
def drive() -> SimulatedDrive:
    return SimulatedDrive(SimConfig(site="site3", duration_s=10.0, grass_height_m=0.0, seed=8))


@settings(max_examples=40, deadline=None)
@given(
    s=st.floats(0.0, 12.0),
    lat=st.floats(-1.0, 1.0),
    height=st.floats(0.3, 3.0),
    azimuth=st.floats(0.0, 2 * np.pi),
    depression=st.floats(0.5, 1.5),
)
# Newton from the tangent plane cycled between 0 and 33.7 m over this curved slope (a miss)
@example(s=11.0, lat=1.0, height=3.0, azimuth=3.0, depression=0.5)
def test_ground_hits_lie_on_the_height_field(
    drive: SimulatedDrive, s: float, lat: float, height: float, azimuth: float, depression: float
) -> None:
    terrain = drive.drive.terrain
    z0 = float(terrain.height_at(np.array([s]), np.array([lat]))[0]) + height
    d = np.array(
        [
            [
                np.cos(depression) * np.cos(azimuth),
                0.1 * np.cos(depression) * np.sin(azimuth),
                -np.sin(depression),
            ]
        ]
    )
    d /= np.linalg.norm(d)
    o = np.array([[s, lat, z0]])
    hits = cast(drive.orchard, o, d, np.random.default_rng(0), 100.0)
    # steep enough to come down inside the alley, short of either row: always the ground
    assert hits.m1[0] == GROUND
    p = o[0] + hits.t1[0] * d[0]
    assert p[2] == pytest.approx(float(terrain.height_at(p[:1], p[1:2])[0]), abs=2e-4)
    assert not np.isfinite(hits.t2[0])


def test_trunk_hits_lie_on_the_trunk(drive: SimulatedDrive) -> None:
    cyl = drive.orchard.cylinders
    k = int(np.nonzero(cyl.material == TRUNK)[0][3])
    # horizontal rays from the alley straight at the trunk, at several heights under the crown
    heights = np.linspace(0.1, 0.5, 5)
    ground = drive.drive.terrain.height_at(np.array([cyl.s[k]]), np.array([cyl.lat[k]]))[0]
    o = np.stack([np.full(5, cyl.s[k]), np.zeros(5), ground + heights], -1)
    d = np.tile([0.0, -1.0 if cyl.lat[k] < 0 else 1.0, 0.0], (5, 1))
    hits = cast(drive.orchard, o, d, np.random.default_rng(1), 100.0)
    assert np.all(hits.m1 == TRUNK)
    p = o + hits.t1[:, None] * d
    np.testing.assert_allclose(np.hypot(p[:, 0] - cyl.s[k], p[:, 1] - cyl.lat[k]), cyl.radius[k], atol=1e-9)
