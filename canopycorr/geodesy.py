"""WGS-84 geodetic <-> local ENU tangent plane, vectorised.

The world frame of the toolkit is ENU about a reference point (usually the first INS fix of a
drive). Exact ECEF round trips, no small-area approximation, so a 1 km drive keeps mm accuracy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def lla_to_ecef(lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike) -> FloatArray:
    """Geodetic (degrees, metres above the ellipsoid) -> ECEF metres, shape (..., 3)."""
    lat = np.deg2rad(np.asarray(lat_deg, dtype=np.float64))
    lon = np.deg2rad(np.asarray(lon_deg, dtype=np.float64))
    alt = np.asarray(alt_m, dtype=np.float64)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    x = (n + alt) * np.cos(lat) * np.cos(lon)
    y = (n + alt) * np.cos(lat) * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + alt) * np.sin(lat)
    return np.stack([x, y, z], axis=-1)


def ecef_to_lla(ecef: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """ECEF metres -> geodetic (lat deg, lon deg, alt m); Bowring's method, sub-mm near the surface."""
    p = np.asarray(ecef, dtype=np.float64)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    b = WGS84_A * (1.0 - WGS84_F)
    ep2 = (WGS84_A**2 - b**2) / b**2
    r = np.hypot(x, y)
    theta = np.arctan2(z * WGS84_A, r * b)
    lat = np.arctan2(z + ep2 * b * np.sin(theta) ** 3, r - WGS84_E2 * WGS84_A * np.cos(theta) ** 3)
    for _ in range(2):  # two Newton-like refinements bring it to machine precision
        n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
        alt = r * np.cos(lat) + z * np.sin(lat) - WGS84_A**2 / n  # valid on the polar axis too
        lat = np.arctan2(z, r * (1.0 - WGS84_E2 * n / (n + alt)))
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    alt = r * np.cos(lat) + z * np.sin(lat) - WGS84_A**2 / n  # valid on the polar axis too
    lon = np.arctan2(y, x)
    return np.rad2deg(lat), np.rad2deg(lon), alt


@dataclass(frozen=True)
class LocalTangentPlane:
    """ENU frame anchored at (lat0, lon0, alt0)."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float = 0.0

    def _rotation(self) -> FloatArray:
        lat, lon = np.deg2rad(self.lat0_deg), np.deg2rad(self.lon0_deg)
        sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
        # rows: east, north, up expressed in ECEF
        return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])

    def to_enu(self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike) -> FloatArray:
        """Geodetic -> ENU metres, shape (..., 3)."""
        origin = lla_to_ecef(self.lat0_deg, self.lon0_deg, self.alt0_m)
        d = lla_to_ecef(lat_deg, lon_deg, alt_m) - origin
        return d @ self._rotation().T

    def to_lla(self, enu: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """ENU metres -> geodetic (lat deg, lon deg, alt m)."""
        origin = lla_to_ecef(self.lat0_deg, self.lon0_deg, self.alt0_m)
        ecef = np.asarray(enu, dtype=np.float64) @ self._rotation() + origin
        return ecef_to_lla(ecef)
