"""Simulation parameters: one frozen record, serialisable to MCAP metadata (str -> str)."""

from __future__ import annotations

import calendar
import json
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from canopycorr.frames import BODY_FRAME, LIDAR_FRAME, Transform, study_mount
from recorder.errors import RecorderError

SITES = ("flat", "site1", "site2", "site3")
RETURN_MODES = ("strongest", "last", "dual")
INS_PROTOCOLS = ("inertiallabs", "nmea")
SITE_TREE_SPACING_M = {"flat": 1.22, "site1": 1.22, "site2": 1.40, "site3": 1.22}
DEFAULT_START_UTC_NS = calendar.timegm((2021, 5, 20, 14, 30, 0)) * 1_000_000_000
METADATA_KEY = "config"
MAX_ENCODABLE_RANGE_M = 65535 * 0.002  # a VLP-16 distance is a uint16 count of 2 mm


class SimConfigError(RecorderError):
    """A simulation parameter out of its range; the message names it."""


@dataclass(frozen=True)
class ClockConfig:
    """The three clocks of a drive, relative to true UTC.

    ``lidar_pps_locked``: the VLP-16 top-of-hour counter follows GPS PPS exactly (PPS status 2 and
    a ``$GPRMC`` in the position packets); otherwise it free-runs at ``lidar_offset_s`` plus
    ``lidar_drift_ppm`` and reports no PPS. The INS stamps GPS time (UTC + ``leap_seconds``).
    Receive times are UTC + ``host_offset_s`` + a fixed latency + half-normal jitter.
    """

    lidar_pps_locked: bool = True
    lidar_offset_s: float = 0.0
    lidar_drift_ppm: float = 0.0
    leap_seconds: int = 18
    host_offset_s: float = 0.0
    lidar_latency_s: float = 0.0004
    lidar_jitter_s: float = 0.0001
    ins_latency_s: float = 0.003
    ins_jitter_s: float = 0.0005

    def __post_init__(self) -> None:
        _check(
            "ClockConfig",
            [
                (self.leap_seconds >= 0, f"leap_seconds {self.leap_seconds} must be >= 0"),
                (
                    abs(self.lidar_drift_ppm) < 1000.0,
                    f"lidar_drift_ppm {self.lidar_drift_ppm} outside +-1000",
                ),
            ]
            + [
                (getattr(self, name) >= 0.0, f"{name} {getattr(self, name)} must be >= 0")
                for name in ("lidar_latency_s", "lidar_jitter_s", "ins_latency_s", "ins_jitter_s")
            ],
        )


@dataclass(frozen=True)
class NoiseConfig:
    """Sensor errors. Angles in degrees, distances in metres, 1-sigma unless named otherwise."""

    range_noise_m: float = 0.004
    dropout_rate: float = 0.002
    reflectivity_noise: float = 4.0
    attitude_noise_deg: float = 0.02
    heading_noise_deg: float = 0.05
    attitude_bias_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw
    rtk_error_m: float = 0.01
    rtk_correlation_s: float = 10.0
    velocity_noise_mps: float = 0.01

    def __post_init__(self) -> None:
        sigmas = (
            "range_noise_m",
            "reflectivity_noise",
            "attitude_noise_deg",
            "heading_noise_deg",
            "rtk_error_m",
            "velocity_noise_mps",
        )
        _check(
            "NoiseConfig",
            [(getattr(self, n) >= 0.0, f"{n} {getattr(self, n)} must be >= 0") for n in sigmas]
            + [
                (0.0 <= self.dropout_rate < 1.0, f"dropout_rate {self.dropout_rate} outside [0, 1)"),
                (self.rtk_correlation_s > 0.0, f"rtk_correlation_s {self.rtk_correlation_s} must be > 0"),
                (len(self.attitude_bias_deg) == 3, "attitude_bias_deg must be (roll, pitch, yaw)"),
            ],
        )


@dataclass(frozen=True)
class SimConfig:
    """Everything that defines a simulated drive; the same config and seed give the same bytes.

    Distances in metres, angles in degrees, times in seconds. ``tree_spacing_m`` of ``None`` takes
    the site's spacing from the study (1.22 m, site2 1.40 m). ``terrain_targets`` overrides the
    site preset with (distance after the reference tree, roll, pitch, yaw) rows to tune to.
    """

    site: str = "site3"
    duration_s: float = 10.0
    seed: int = 0
    rpm: float = 300.0
    return_mode: str = "strongest"
    ins_rate_hz: float = 50.0
    ins_protocol: str = "inertiallabs"
    speed_kmh: float = 4.5
    speed_variation_kmh: float = 0.4
    steering_wander_m: float = 0.02
    heading_deg: float = 136.0
    tree_spacing_m: float | None = None
    row_distance_m: float = 5.0
    tree_height_m: float = 3.5
    tree_width_m: float = 1.2
    missing_tree_rate: float = 0.06
    pole_every_trees: int = 8
    wire_heights_m: tuple[float, ...] = (0.8, 1.6, 2.4)
    grass_height_m: float = 0.12
    reference_tree: int = 4
    terrain_targets: tuple[tuple[float, float, float, float], ...] | None = None
    wheelbase_m: float = 1.9
    track_m: float = 1.3
    lidar_height_m: float = 1.70
    mount_rotation: tuple[tuple[float, float, float], ...] = tuple(
        map(tuple, study_mount().rotation.tolist())
    )
    mount_translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    distances_m: tuple[float, ...] = (2.44, 4.88, 7.32)
    max_range_m: float = 100.0
    min_range_m: float = 0.5
    position_rate_hz: float = 147.0
    origin_lat_deg: float = 39.9390
    origin_lon_deg: float = -77.2568
    origin_alt_m: float = 190.0
    geoid_separation_m: float = -33.0
    start_utc_ns: int = DEFAULT_START_UTC_NS
    azimuth0_deg: float = 0.0
    clock: ClockConfig = field(default_factory=ClockConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)

    def __post_init__(self) -> None:
        checks = [
            (self.site in SITES, f"site {self.site!r} not in {SITES}"),
            (self.duration_s > 0, f"duration_s {self.duration_s} must be > 0"),
            (300.0 <= self.rpm <= 1200.0, f"rpm {self.rpm} outside 300..1200"),
            (self.return_mode in RETURN_MODES, f"return_mode {self.return_mode!r} not in {RETURN_MODES}"),
            (1.0 <= self.ins_rate_hz <= 200.0, f"ins_rate_hz {self.ins_rate_hz} outside 1..200"),
            (
                self.ins_protocol in INS_PROTOCOLS,
                f"ins_protocol {self.ins_protocol!r} not in {INS_PROTOCOLS}",
            ),
            (0.5 <= self.speed_kmh <= 20.0, f"speed_kmh {self.speed_kmh} outside 0.5..20"),
            (self.row_distance_m > 2 * self.tree_width_m, "row_distance_m must exceed two tree widths"),
            (self.reference_tree >= 0, "reference_tree must be >= 0"),
            (0.0 <= self.missing_tree_rate < 1.0, "missing_tree_rate must be in [0, 1)"),
            (self.seed >= 0, f"seed {self.seed} must be >= 0"),
            (
                0.0 <= self.speed_variation_kmh < self.speed_kmh,
                f"speed_variation_kmh {self.speed_variation_kmh} outside [0, speed_kmh)",
            ),
            (self.steering_wander_m >= 0.0, f"steering_wander_m {self.steering_wander_m} must be >= 0"),
            (
                self.tree_spacing_m is None or self.tree_spacing_m >= 0.3,
                f"tree_spacing_m {self.tree_spacing_m} must be >= 0.3",
            ),
            (self.tree_height_m > 1.0, f"tree_height_m {self.tree_height_m} must be > 1"),
            (self.tree_width_m > 0.1, f"tree_width_m {self.tree_width_m} must be > 0.1"),
            (self.pole_every_trees >= 1, f"pole_every_trees {self.pole_every_trees} must be >= 1"),
            (all(h > 0.0 for h in self.wire_heights_m), "wire_heights_m must be > 0"),
            (self.grass_height_m >= 0.0, f"grass_height_m {self.grass_height_m} must be >= 0"),
            (self.wheelbase_m > 0.0 and self.track_m > 0.0, "wheelbase_m and track_m must be > 0"),
            (self.lidar_height_m > 0.0, f"lidar_height_m {self.lidar_height_m} must be > 0"),
            (
                0.0 <= self.min_range_m < self.max_range_m <= MAX_ENCODABLE_RANGE_M,
                f"ranges {self.min_range_m}..{self.max_range_m} m must satisfy "
                f"0 <= min_range_m < max_range_m <= {MAX_ENCODABLE_RANGE_M} (uint16 of 2 mm)",
            ),
            (self.position_rate_hz > 0.0, f"position_rate_hz {self.position_rate_hz} must be > 0"),
            (
                len(self.distances_m) > 0 and all(d > 0.0 for d in self.distances_m),
                f"distances_m {self.distances_m} must be one or more distances > 0",
            ),
        ]
        _check("SimConfig", checks)

    @property
    def spacing_m(self) -> float:
        """Tree spacing in effect."""
        return self.tree_spacing_m if self.tree_spacing_m is not None else SITE_TREE_SPACING_M[self.site]

    @property
    def body_T_lidar(self) -> Transform:
        """``base_link_T_velodyne`` of this drive."""
        return Transform(
            BODY_FRAME, LIDAR_FRAME, np.array(self.mount_rotation), np.array(self.mount_translation)
        )

    @property
    def mount(self) -> Transform:
        """``base_link_T_velodyne`` (alias of :attr:`body_T_lidar`)."""
        return self.body_T_lidar

    def with_mount(self, base_link_T_velodyne: Transform) -> SimConfig:
        """A copy with another LiDAR mount extrinsic."""
        r = base_link_T_velodyne.rotation
        t = base_link_T_velodyne.translation
        return replace(
            self,
            mount_rotation=tuple((float(a), float(b), float(c)) for a, b, c in r.tolist()),
            mount_translation=(float(t[0]), float(t[1]), float(t[2])),
        )

    def with_(self, **changes: Any) -> SimConfig:
        """A copy with some fields changed."""
        return replace(self, **changes)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> SimConfig:
        raw = json.loads(text)
        return _build(cls, raw)

    def to_metadata(self) -> dict[str, str]:
        """Metadata record values (all str): the whole config as JSON plus a few readable keys."""
        return {
            METADATA_KEY: self.to_json(),
            "site": self.site,
            "seed": str(self.seed),
            "duration_s": repr(self.duration_s),
            "rpm": repr(self.rpm),
            "return_mode": self.return_mode,
            "ins_protocol": self.ins_protocol,
        }

    @classmethod
    def from_metadata(cls, values: dict[str, str]) -> SimConfig:
        """Inverse of :meth:`to_metadata`."""
        if METADATA_KEY not in values:
            raise SimConfigError(f"simulation metadata has no {METADATA_KEY!r} key")
        return cls.from_json(values[METADATA_KEY])


def _check(owner: str, checks: list[tuple[bool, str]]) -> None:
    """Raise :class:`SimConfigError` naming the first failed check."""
    for ok, message in checks:
        if not ok:
            raise SimConfigError(f"{owner}: {message}")


def _tupleize(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_tupleize(v) for v in value)
    return value


def _build(cls: Any, raw: dict[str, Any]) -> Any:
    known = {f.name: f for f in fields(cls)}
    unknown = set(raw) - set(known)
    if unknown:
        raise SimConfigError(f"{cls.__name__}: unknown keys {sorted(unknown)}")
    kwargs: dict[str, Any] = {}
    for name, value in raw.items():
        if name == "clock":
            kwargs[name] = _build(ClockConfig, value)
        elif name == "noise":
            kwargs[name] = _build(NoiseConfig, value)
        else:
            kwargs[name] = _tupleize(value)
    return cls(**kwargs)
