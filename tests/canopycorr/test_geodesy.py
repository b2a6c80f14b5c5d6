"""Tests of WGS-84 <-> ECEF <-> local ENU: exact anchors, round trips, axes and scale."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from canopycorr.geodesy import WGS84_A, WGS84_E2, WGS84_F, LocalTangentPlane, ecef_to_lla, lla_to_ecef

WGS84_B = WGS84_A * (1.0 - WGS84_F)
ORCHARD = LocalTangentPlane(39.9390, -77.2568, 180.0)  # Biglerville, PA

lats = st.floats(-89.99, 89.99)
lons = st.floats(-180.0, 180.0)
alts = st.floats(-500.0, 9000.0)


def test_ecef_anchors() -> None:
    np.testing.assert_allclose(lla_to_ecef(0.0, 0.0, 0.0), [WGS84_A, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(lla_to_ecef(0.0, 90.0, 100.0), [0.0, WGS84_A + 100.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(lla_to_ecef(90.0, 0.0, 0.0), [0.0, 0.0, WGS84_B], atol=1e-6)
    np.testing.assert_allclose(lla_to_ecef(-90.0, 0.0, 10.0), [0.0, 0.0, -WGS84_B - 10.0], atol=1e-6)
    assert abs(WGS84_B - 6356752.314245) < 1e-6  # the published semi-minor axis


@pytest.mark.parametrize("z", [WGS84_B + 100.0, -WGS84_B - 100.0])
def test_ecef_to_lla_on_the_polar_axis(z) -> None:
    lat, _, alt = ecef_to_lla(np.array([0.0, 0.0, z]))
    assert float(lat) == pytest.approx(math.copysign(90.0, z), abs=1e-12)
    assert float(alt) == pytest.approx(100.0, abs=1e-6)


@settings(max_examples=300, deadline=None)
@given(lats, lons, alts)
def test_ecef_round_trip(lat, lon, alt) -> None:
    ecef = lla_to_ecef(lat, lon, alt)
    lat2, lon2, alt2 = ecef_to_lla(ecef)
    assert float(alt2) == pytest.approx(alt, abs=1e-6)
    assert float(lat2) == pytest.approx(lat, abs=1e-10)  # 1e-10 deg is 11 um
    assert abs((float(lon2) - lon + 180.0) % 360.0 - 180.0) < 1e-10
    np.testing.assert_allclose(lla_to_ecef(lat2, lon2, alt2), ecef, atol=1e-6)


def test_origin_maps_to_zero() -> None:
    np.testing.assert_allclose(
        ORCHARD.to_enu(ORCHARD.lat0_deg, ORCHARD.lon0_deg, ORCHARD.alt0_m), 0.0, atol=1e-9
    )
    lat, lon, alt = ORCHARD.to_lla(np.zeros(3))
    assert (float(lat), float(lon), float(alt)) == pytest.approx((39.9390, -77.2568, 180.0), abs=1e-9)


def test_enu_axes_and_scale() -> None:
    lat0 = math.radians(ORCHARD.lat0_deg)
    n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * math.sin(lat0) ** 2)  # prime vertical radius
    m = WGS84_A * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * math.sin(lat0) ** 2) ** 1.5  # meridian radius
    h = ORCHARD.alt0_m
    d = 1e-6  # degrees: about 0.1 m, small enough for the local radii to hold to 1e-6 relative
    north = ORCHARD.to_enu(ORCHARD.lat0_deg + d, ORCHARD.lon0_deg, h)
    east = ORCHARD.to_enu(ORCHARD.lat0_deg, ORCHARD.lon0_deg + d, h)
    up = ORCHARD.to_enu(ORCHARD.lat0_deg, ORCHARD.lon0_deg, h + 12.5)
    np.testing.assert_allclose(north, [0.0, (m + h) * math.radians(d), 0.0], rtol=0, atol=1e-7)
    np.testing.assert_allclose(
        east, [(n + h) * math.cos(lat0) * math.radians(d), 0.0, 0.0], rtol=0, atol=1e-7
    )
    np.testing.assert_allclose(up, [0.0, 0.0, 12.5], atol=1e-9)


def test_enu_preserves_ecef_distances() -> None:
    lat = ORCHARD.lat0_deg + np.array([0.0, 0.005, -0.003, 0.01])
    lon = ORCHARD.lon0_deg + np.array([0.0, 0.004, 0.009, -0.01])
    alt = np.array([180.0, 190.0, 175.0, 230.0])
    enu = ORCHARD.to_enu(lat, lon, alt)
    ecef = lla_to_ecef(lat, lon, alt)
    d_enu = np.linalg.norm(enu[:, None] - enu[None], axis=-1)
    d_ecef = np.linalg.norm(ecef[:, None] - ecef[None], axis=-1)
    np.testing.assert_allclose(d_enu, d_ecef, atol=1e-8)
    assert d_enu.max() > 1000.0  # a km-scale check, not a few metres


@settings(max_examples=300, deadline=None)
@given(st.floats(-5000.0, 5000.0), st.floats(-5000.0, 5000.0), st.floats(-200.0, 500.0))
def test_enu_round_trip_mm_exact_over_km(e, n, u) -> None:
    enu = np.array([e, n, u])
    lat, lon, alt = ORCHARD.to_lla(enu)
    back = ORCHARD.to_enu(lat, lon, alt)
    assert np.abs(back - enu).max() < 1e-6  # a micrometre, well inside the millimetre promise


def test_enu_vectorises() -> None:
    lat = np.full((2, 3), ORCHARD.lat0_deg)
    enu = ORCHARD.to_enu(lat, np.full((2, 3), ORCHARD.lon0_deg), np.arange(6.0).reshape(2, 3))
    assert enu.shape == (2, 3, 3)
    np.testing.assert_allclose(enu[..., 2], np.arange(6.0).reshape(2, 3) - 180.0, atol=1e-8)
    lat2, _, alt2 = ORCHARD.to_lla(enu)
    assert lat2.shape == (2, 3)
    np.testing.assert_allclose(alt2, np.arange(6.0).reshape(2, 3), atol=1e-8)
