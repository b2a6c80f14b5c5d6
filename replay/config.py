"""What to replay and how: the validated replay settings and the pipeline's settings made from them."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

from canopycorr.correction import DEFAULT_MODEL, MODEL_NAMES
from canopycorr.ground import Roi
from canopycorr.pipeline import STUDY_DISTANCES_M, PipelineConfig
from canopycorr.timeline import DEFAULT_MAX_GAP_S
from replay.errors import ReplayInputError
from replay.lidar import TimeRange

#: Tree spacing (m) when neither the options nor the drive's simulation record give one.
DEFAULT_SPACING_M = 1.22
#: Plausible sensor-to-nozzle distances: a sprayer's nozzles sit a few metres behind the sensor
#: (the study: 2.44-7.32 m); beyond 20 m the INS track between sensing and spraying is the
#: correction, not the canopy (and 244 is 2.44 typed without its point).
MAX_DISTANCE_M = 20.0
MAX_BOUNDARY_THIN_M = 0.5
MAX_WORKERS = 64


@dataclass(frozen=True)
class ReplayConfig:
    """What to replay and how. Bands are in base_link metres (target row on the right, y < 0)."""

    models: tuple[str, ...] = (DEFAULT_MODEL,)
    distances_m: tuple[float, ...] = STUDY_DISTANCES_M
    window: TimeRange = field(default_factory=TimeRange)
    recover: bool = False
    lidar_model: str | None = None
    deskew: bool = False
    nominal_spacing_m: float | None = None
    row_band_y: tuple[float, float] = (-3.75, -1.75)
    band_z: tuple[float, float] = (-2.5, 2.5)
    canopy_min_z: float = -1.0
    distance_method: str = "track"
    seed: int = 0
    boundary_thin_m: float | None = None
    workers: int = 1
    decode_in_worker: bool = False  # decoding in a process of its own (the CLI's, with tree workers)
    keep_points: bool = False
    lookahead_spacings: float = 3.0
    ins_max_gap_s: float = DEFAULT_MAX_GAP_S  # longest INS gap a query may fall in (--ins-max-gap)
    trees: bool = True  # False: no tree finding or pipeline, only the band stages (live correction)

    def __post_init__(self) -> None:
        bad = [m for m in self.models if m not in MODEL_NAMES]
        if not self.models or bad:
            raise ReplayInputError(f"--model must be among {', '.join(MODEL_NAMES)} or 'all', got {bad}")
        if not self.distances_m or any(not (0 < d <= MAX_DISTANCE_M) for d in self.distances_m):
            raise ReplayInputError(
                f"--distances must be sensor-to-nozzle metres in (0, {MAX_DISTANCE_M:g}], got "
                + ",".join(f"{d:g}" for d in self.distances_m)
            )
        if len(set(self.distances_m)) != len(self.distances_m):
            raise ReplayInputError(f"--distances names a distance twice: {self.distances_m}")
        if not 0 <= self.workers <= MAX_WORKERS:
            raise ReplayInputError(f"--workers must be in 0..{MAX_WORKERS}, got {self.workers}")
        if not (self.ins_max_gap_s > 0 and math.isfinite(self.ins_max_gap_s)):
            raise ReplayInputError(f"--ins-max-gap must be positive seconds, got {self.ins_max_gap_s}")
        thin = self.boundary_thin_m
        if thin is not None and not (0 < thin <= MAX_BOUNDARY_THIN_M):
            raise ReplayInputError(
                f"--boundary-thin must be a cell size in metres in (0, {MAX_BOUNDARY_THIN_M:g}], got {thin}"
            )
        for name, value in (("--start", self.window.start_s), ("--end", self.window.end_s)):
            if value is not None and not math.isfinite(value):
                raise ReplayInputError(f"{name} must be a finite number of seconds, got {value}")


def pipeline_config(config: ReplayConfig) -> PipelineConfig:
    """The pipeline's settings: the tree frame is already cut to the tree, the ROI keeps the band."""
    roi = Roi(x=(-5.0, 5.0), y=config.row_band_y, z=config.band_z)
    return PipelineConfig(
        roi=roi,
        distances_m=tuple(config.distances_m),
        models=tuple(config.models),
        distance_method=config.distance_method,
        seed=config.seed,
        boundary_thin_m=config.boundary_thin_m,
        deskew=False,
    )


def default_workers() -> int:
    """One tree worker per core beside the main process's: the main process reads, decodes and
    logs, and runs trees itself whenever the workers' queue is full, so every core is busy with
    no more processes than cores."""
    return max(1, (os.cpu_count() or 2) - 1)


__all__ = ["DEFAULT_MODEL", "MAX_DISTANCE_M", "ReplayConfig", "default_workers", "pipeline_config"]
