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

import numpy as np
from numpy.typing import NDArray

from canopycorr.correction import Pose
from canopycorr.errors import CanopycorrError
from canopycorr.frames import attitude_to_matrix
from canopycorr.prescription import PREDICT_WINDOW, Prescription, SprayScore, predict_pose, spray_score
from canopycorr.timeline import InsTimeline
from recorder import logformat as lf
from replay.band import BandScan
from replay.drive_info import DriveFacts
from replay.errors import ReplayInputError
from replay.prescribe import DEFAULT_MOUNT_HEIGHT_M, PrescriptionConfig, prescribe_slice
from replay.prescription_out import PrescriptionBlock
from replay.slices import SliceAccumulator, SliceCloud
from replay.spray_truth import true_section_densities
from replay.truth_window import TruthWindow

FloatArray = NDArray[np.float64]
#: Slices' prescription blocks merged into one every this many (their fixed overhead is a few
#: hundred bytes a block).
MERGE_SLICES = 256


def mount_height(info: DriveFacts) -> float:
    """base_link's height above the ground: the simulator's LiDAR height less the mount's
    offset on simulated drives, else :data:`~replay.prescribe.DEFAULT_MOUNT_HEIGHT_M`."""
    sim = info.metadata.get(lf.METADATA_SIMULATION, {})
    try:
        height = json.loads(sim["config"])["lidar_height_m"]
    except (KeyError, TypeError, ValueError):
        return DEFAULT_MOUNT_HEIGHT_M
    return float(height) - float(info.mount.translation[2])


#: Which pose a prescription is made with: the INS pose at the actual arrival (the twin), or the
#: one the live prescriber would have, extrapolated from the newest two INS samples at the time
#: the prescription is due (``lead_s`` before the arrival).
POSE_ARRIVAL = "arrival"
POSE_PREDICTED = "predicted"
POSES = (POSE_ARRIVAL, POSE_PREDICTED)


def predicted_pose(
    timeline: InsTimeline, t_arrive_s: float, lead_s: float, *, window: int = PREDICT_WINDOW
) -> tuple[Pose, float] | None:
    """The pose at ``t_arrive_s`` as the live prescriber predicts it ``lead_s`` before, from the
    newest ``window`` INS samples then (:func:`canopycorr.prescription.predict_pose`), and the
    newest sample's time; None with fewer than two samples by then."""
    k = int(np.searchsorted(timeline.t_s, t_arrive_s - lead_s, side="right"))
    if k < 2:
        return None
    rows = slice(max(k - window, 0), k)
    rot = attitude_to_matrix(timeline.roll_deg[rows], timeline.pitch_deg[rows], timeline.yaw_deg[rows])
    pose = predict_pose(timeline.t_s[rows], rot, timeline.position_enu[rows], t_arrive_s, window=window)
    return pose, float(timeline.t_s[k - 1])


class PrescriptionStage:
    """A :class:`~replay.stages.BandStage` collecting the prescriptions of a whole drive.

    ``pose``: :data:`POSE_ARRIVAL` (the offline twin) or :data:`POSE_PREDICTED` (what the live
    prescriber would send, without its delivery latencies).
    """

    def __init__(
        self, config: PrescriptionConfig, truth: TruthWindow | None = None, *, pose: str = POSE_ARRIVAL
    ) -> None:
        if pose not in POSES:
            raise ReplayInputError(f"prescription pose must be one of {', '.join(POSES)}, got {pose!r}")
        self.config = config
        self.pose = pose
        # Every band point is kept: on the simulated slopes rigid moves points by up to 1.4 m in
        # height at 7.32 m, so no cut below the sections is safe for every model and distance.
        self._slices = SliceAccumulator(config.slice_m)
        self._truth = truth
        self._blocks: list[PrescriptionBlock] = []  # a slice each, merged every MERGE_SLICES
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
        arrivals = self._arrivals(cloud, timeline)
        made = [
            prescribe_slice(cloud, d, model, pose, arrivals[d], cfg, pose_time_s=pose_time)
            for d, (pose, pose_time) in self._poses(arrivals, timeline).items()
            for model in cfg.models
        ]
        if not made:
            return
        true = None
        if self._truth is not None:
            truth = true_section_densities(self._truth, cloud, timeline, sorted(arrivals), cfg)
            if isinstance(truth, str):
                self._notes[truth] += 1
            else:
                nan = np.full(len(cfg.sections), np.nan)
                true = np.array([truth.get(p.distance_m, nan) for p in made])
        self._blocks.append(PrescriptionBlock.of(made, true))
        if len(self._blocks) >= MERGE_SLICES:
            self._blocks = [PrescriptionBlock.concat(self._blocks)]

    @property
    def block(self) -> PrescriptionBlock:
        """Every prescription so far, as one block of arrays."""
        self._blocks = [PrescriptionBlock.concat(self._blocks)]
        return self._blocks[0]

    @property
    def prescriptions(self) -> list[Prescription]:
        """Every prescription so far, as records."""
        return self.block.records()

    def _poses(self, arrivals: dict[float, float], timeline: InsTimeline) -> dict[float, tuple[Pose, float]]:
        """The pose of each arrival and the time of the newest INS sample it came from."""
        if not arrivals:
            return {}
        if self.pose == POSE_ARRIVAL:
            times = np.array(list(arrivals.values()))
            rotations, positions = timeline.poses_at(times)
            # interpolated between the samples around the arrival: the newer of them is its source
            newest = timeline.t_s[np.minimum(np.searchsorted(timeline.t_s, times), len(timeline.t_s) - 1)]
            return {
                d: (Pose(t, rotations[k], positions[k]), float(newest[k]))
                for k, (d, t) in enumerate(arrivals.items())
            }
        out = {}
        for d, t in arrivals.items():
            got = predicted_pose(timeline, t, self.config.lead_s)
            if got is None:
                self._notes["slice-nozzle arrivals too early to predict (fewer than two INS samples)"] += 1
            else:
                out[d] = got
        return out

    def _arrivals(self, cloud: SliceCloud, timeline: InsTimeline) -> dict[float, float]:
        """Each nozzle's arrival at the slice's start (device time) where the INS covers it."""
        out: dict[float, float] = {}
        for d in self.config.distances_m:
            try:
                t = float(timeline.time_at_distance(cloud.row_start_m + d))
            except CanopycorrError:
                self.arrivals_outside += 1
                self._notes[f"slice-nozzle arrivals outside the INS coverage (d = {d:g} m)"] += 1
                continue
            out[d] = t
        return out

    def scores(self) -> list[dict[str, object]]:
        """Per model and distance: the spray score against the truth (simulated drives)."""
        b = self.block
        scored = ~np.isnan(b.true_density_pts_m2).any(axis=1) if len(b) else np.zeros(0, bool)
        threshold = self.config.table.canopy_threshold_pts_m2
        out: list[dict[str, object]] = []
        for model in self.config.models:
            for d in self.config.distances_m:
                rows = scored & (b.model == model) & (b.distance_m == d)
                if not rows.any():
                    continue
                s = spray_score(b.rate_pct[rows] > 0, b.true_density_pts_m2[rows] >= threshold)
                out.append(score_entry(model, d, s, int(rows.sum())))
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


__all__ = [
    "POSES",
    "POSE_ARRIVAL",
    "POSE_PREDICTED",
    "PrescriptionStage",
    "mount_height",
    "predicted_pose",
    "score_entry",
]
