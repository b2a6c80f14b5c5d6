"""The offline twin of the live prescriber: every slice's prescriptions from a recorded drive.

For every complete slice (:mod:`replay.slices`), every nozzle distance and every model (``none``
and the replay's models), the slice's points are carried into the nozzle frame with the INS pose
at the nozzle's *actual* arrival, the time the track distance reaches ``row_start_m + d``
(:func:`replay.prescribe.prescribe_slice`). A slice whose arrival lies outside the INS coverage
is noted, not guessed. On simulated drives every section-slice is also scored against the truth
(:mod:`replay.spray_truth`): the same points placed with the true poses, in the true nozzle frame
at the true arrival.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from canopycorr.errors import CanopycorrError
from canopycorr.prescription import Prescription, SprayScore, spray_score
from canopycorr.timeline import InsTimeline
from recorder import logformat as lf
from replay.band import BandScan
from replay.drive_info import DriveFacts
from replay.prescribe import DEFAULT_MOUNT_HEIGHT_M, PrescriptionConfig, prescribe_slice
from replay.slices import SliceAccumulator, SliceCloud
from replay.spray_truth import true_section_densities
from replay.truth_window import TruthWindow

FloatArray = NDArray[np.float64]

#: Band points more than this far (m) below the lowest section in base_link are no canopy in
#: any model: a correction moves a point by well under a metre in height.
CANOPY_MARGIN_M = 1.0


def mount_height(info: DriveFacts) -> float:
    """base_link's height above the ground: the simulator's LiDAR height less the mount's
    offset on simulated drives, else :data:`~replay.prescribe.DEFAULT_MOUNT_HEIGHT_M`."""
    sim = info.metadata.get(lf.METADATA_SIMULATION, {})
    try:
        height = json.loads(sim["config"])["lidar_height_m"]
    except (KeyError, TypeError, ValueError):
        return DEFAULT_MOUNT_HEIGHT_M
    return float(height) - float(info.mount.translation[2])


@dataclass(frozen=True)
class SprayCell:
    """A slice's sections for one model and distance: sprayed (rate > 0) and true canopy."""

    model: str
    distance_m: float
    sprayed: NDArray[np.bool_]
    canopy: NDArray[np.bool_]


class PrescriptionStage:
    """A :class:`~replay.stages.BandStage` collecting the prescriptions of a whole drive."""

    def __init__(self, config: PrescriptionConfig, truth: TruthWindow | None = None) -> None:
        self.config = config
        lowest = min(s.z_min_m for s in config.sections)
        self._slices = SliceAccumulator(
            config.slice_m, min_z_m=lowest - config.mount_height_m - CANOPY_MARGIN_M
        )
        self._truth = truth
        self.prescriptions: list[Prescription] = []
        self.true_density: dict[tuple[float, float], FloatArray] = {}  # (row_start_m, distance)
        self.cells: list[SprayCell] = []
        self.slices = 0
        self.arrivals_outside = 0  # (slice, distance) pairs whose arrival the INS does not cover
        self._notes: Counter[str] = Counter()

    def add(self, band: BandScan, timeline: InsTimeline) -> None:
        for cloud in self._slices.add(band, timeline):
            self._slice(cloud, timeline)

    def finish(self, timeline: InsTimeline) -> None:
        for cloud in self._slices.finish():
            self._slice(cloud, timeline)

    @property
    def notes(self) -> tuple[str, ...]:
        """What was left out and why, one line per reason with its count."""
        lines = [f"{n} {reason}" for reason, n in sorted(self._notes.items())]
        lines += self._slices.notes
        if self._slices.points_late:
            lines.append(f"{self._slices.points_late} band points fell behind slices already complete")
        return tuple(lines)

    def _slice(self, cloud: SliceCloud, timeline: InsTimeline) -> None:
        self.slices += 1
        cfg = self.config
        arrivals: dict[float, float] = {}
        for d in cfg.distances_m:
            try:
                t_arrive = float(timeline.time_at_distance(cloud.row_start_m + d))
                pose = timeline.pose_at(t_arrive)
            except CanopycorrError:
                self.arrivals_outside += 1
                self._notes[f"slice-nozzle arrivals outside the INS coverage (d = {d:g} m)"] += 1
                continue
            arrivals[d] = t_arrive
            for model in cfg.models:
                self.prescriptions.append(prescribe_slice(cloud, d, model, pose, t_arrive, cfg))
        if self._truth is None or not arrivals:
            return
        truth = true_section_densities(self._truth, cloud, timeline, sorted(arrivals), cfg)
        if isinstance(truth, str):
            self._notes[truth] += 1
            return
        threshold = cfg.table.canopy_threshold_pts_m2
        for p in self.prescriptions[-len(arrivals) * len(cfg.models) :]:
            dens = truth.get(p.distance_m)
            if dens is None:
                continue
            self.true_density[(cloud.row_start_m, p.distance_m)] = dens
            sprayed = np.array([s.rate_pct > 0 for s in p.sections])
            self.cells.append(SprayCell(p.model, p.distance_m, sprayed, dens >= threshold))

    def scores(self) -> list[dict[str, object]]:
        """Per model and distance: the spray score against the truth (simulated drives)."""
        out: list[dict[str, object]] = []
        for model in self.config.models:
            for d in self.config.distances_m:
                cells = [c for c in self.cells if c.model == model and c.distance_m == d]
                if not cells:
                    continue
                s = spray_score(np.stack([c.sprayed for c in cells]), np.stack([c.canopy for c in cells]))
                out.append(score_entry(model, d, s, len(cells)))
        return out


def score_entry(model: str, distance_m: float, s: SprayScore, slices: int) -> dict[str, object]:
    """A spray score as the summary's ``spray`` entry (JSON: NaN shares become null)."""

    def pct(v: float) -> float | None:
        return None if np.isnan(v) else round(v, 3)

    return {
        "model": model,
        "distance_m": distance_m,
        "spray_on_canopy_pct": pct(s.on_canopy_pct),
        "spray_on_air_pct": pct(s.on_air_pct),
        "canopy_cells": s.canopy_cells,
        "sprayed_cells": s.sprayed_cells,
        "slices": slices,
    }


__all__ = ["CANOPY_MARGIN_M", "PrescriptionStage", "SprayCell", "mount_height", "score_entry"]
