"""A replay's settings as JSON, and the provenance record every output carries.

The same record goes into the results file's parquet metadata (key ``canopycorr``), the summary
JSON and golden files: the software version, the replay options (``replay``: what a
golden check compares and replays with), the method's fixed parameters (``method``: for the
record) and the drive's identity (:mod:`replay.drive_id`).
"""

from __future__ import annotations

from typing import Any

from canopycorr import __version__
from canopycorr.timeline import DEFAULT_MAX_GAP_S
from replay.engine import ReplayConfig, pipeline_config
from replay.errors import ReplayError
from replay.reader import TimeRange


class SettingsError(ReplayError):
    """Stored replay settings that are incomplete or invalid."""


def config_to_json(config: ReplayConfig) -> dict[str, Any]:
    """The replay options that change the results (not workers or recovery)."""
    return {
        "models": list(config.models),
        "distances_m": list(config.distances_m),
        "start_s": config.window.start_s,
        "end_s": config.window.end_s,
        "deskew": config.deskew,
        "lidar_model": config.lidar_model,
        "distance_method": config.distance_method,
        "seed": config.seed,
        "boundary_thin_m": config.boundary_thin_m,
        "ins_max_gap_s": config.ins_max_gap_s,
    }


def config_from_json(d: dict[str, Any], *, workers: int = 1) -> ReplayConfig:
    """The :class:`ReplayConfig` of stored options (:class:`SettingsError` naming what is wrong)."""
    try:
        return ReplayConfig(
            models=tuple(d["models"]),
            distances_m=tuple(float(x) for x in d["distances_m"]),
            window=TimeRange(d.get("start_s"), d.get("end_s")),
            deskew=bool(d.get("deskew", False)),
            lidar_model=d.get("lidar_model"),
            distance_method=d.get("distance_method", "track"),
            seed=int(d.get("seed", 0)),
            boundary_thin_m=None if d.get("boundary_thin_m") is None else float(d["boundary_thin_m"]),
            ins_max_gap_s=float(d.get("ins_max_gap_s", DEFAULT_MAX_GAP_S)),  # older files: the default
            workers=workers,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise SettingsError(f"stored replay settings are incomplete or invalid: {exc}") from exc


def method_to_json(config: ReplayConfig) -> dict[str, Any]:
    """The method's fixed parameters under these options (ROI, ground fit, grid, boundary)."""
    p = pipeline_config(config)
    return {
        "roi_x_m": list(p.roi.x),
        "roi_y_m": list(p.roi.y),
        "roi_z_m": list(p.roi.z),
        "canopy_min_z_m": config.canopy_min_z,
        "ground_max_distance_m": p.ground_max_distance_m,
        "ground_max_angle_deg": p.ground_max_angle_deg,
        "ground_iterations": p.ground_iterations,
        "ground_confidence": p.ground_confidence,
        "cell_size_m": list(p.cell_size),
        "boundary_shrink": p.shrink,
        "speed_mps": p.speed_mps,
    }


def provenance(config: ReplayConfig, drive: dict[str, Any]) -> dict[str, Any]:
    """Version, settings and drive identity: what every output of a replay carries."""
    return {
        "software": {"name": "canopycorr", "version": __version__},
        "replay": config_to_json(config),
        "method": method_to_json(config),
        "drive": drive,
    }


def settings_difference(golden: dict[str, Any], actual: dict[str, Any]) -> list[str]:
    """One line per replay option that differs between two ``replay`` records."""
    lines = []
    for key in sorted(set(golden) | set(actual)):
        g, a = golden.get(key), actual.get(key)
        if g != a:
            lines.append(f"{key}: golden file was made with {_fmt(g)}, this replay uses {_fmt(a)}")
    return lines


def _fmt(v: Any) -> str:
    if isinstance(v, list):
        return ",".join(_fmt(x) for x in v) or "(none)"
    return "(default)" if v is None else f"{v:g}" if isinstance(v, float) else str(v)
