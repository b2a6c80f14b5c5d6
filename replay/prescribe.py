"""One slice's prescription for one nozzle: its points carried to the nozzle, binned by height.

Shared by the offline twin (:mod:`replay.prescription_stage`, the pose at the actual arrival) and
the live prescriber (the pose predicted to the arrival): both call :func:`prescribe_slice` with
a :class:`PrescriptionConfig`, so the two differ only in the pose and its time.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from canopycorr.correction import Pose
from canopycorr.frames import Transform, nozzle_lever_arm
from canopycorr.prescription import (
    DEFAULT_LEAD_S,
    DEFAULT_RATE_TABLE,
    DEFAULT_SECTIONS,
    DEFAULT_SLICE_M,
    MODEL_NONE,
    PRESCRIPTION_MODELS,
    Prescription,
    RateTable,
    Section,
    check_sections,
    part_transforms,
    section_rates,
)
from canopycorr.timeline import STUDY_DISTANCES_M
from replay.errors import ReplayInputError
from replay.slices import SliceCloud

FloatArray = NDArray[np.float64]

#: The LiDAR (base_link origin) above the ground on level ground (m): the simulator's default
#: ``lidar_height_m`` and the study's mount.
DEFAULT_MOUNT_HEIGHT_M = 1.70


@lru_cache(maxsize=64)
def _lever_arm(distance_m: float) -> Transform:
    return nozzle_lever_arm(distance_m)


@dataclass(frozen=True)
class PrescriptionConfig:
    """How prescriptions are made: slices, sections, the rate table, nozzles, models and timing.

    ``models`` are prescription model names (``"none"`` and the correction models);
    ``mount_height_m`` is base_link's height above the ground, so a point's height above the
    ground is its nozzle-frame z plus that (the nozzles hang at base_link's height).
    """

    slice_m: float = DEFAULT_SLICE_M
    sections: tuple[Section, ...] = DEFAULT_SECTIONS
    table: RateTable = DEFAULT_RATE_TABLE
    distances_m: tuple[float, ...] = STUDY_DISTANCES_M
    models: tuple[str, ...] = (MODEL_NONE, "rigid")
    lead_s: float = DEFAULT_LEAD_S
    mount_height_m: float = DEFAULT_MOUNT_HEIGHT_M

    def __post_init__(self) -> None:
        if not (np.isfinite(self.slice_m) and 0 < self.slice_m <= 5.0):
            raise ReplayInputError(f"--slice must be metres in (0, 5], got {self.slice_m}")
        try:
            object.__setattr__(self, "sections", check_sections(self.sections))
        except ValueError as exc:
            raise ReplayInputError(f"--sections: {exc}") from None
        if not self.distances_m or any(not (np.isfinite(d) and d > 0) for d in self.distances_m):
            raise ReplayInputError(f"prescription distances must be positive metres, got {self.distances_m}")
        bad = [m for m in self.models if m not in PRESCRIPTION_MODELS]
        if not self.models or bad or len(set(self.models)) != len(self.models):
            raise ReplayInputError(
                f"prescription models must be distinct names among {', '.join(PRESCRIPTION_MODELS)}, got "
                f"{self.models}"
            )
        if not (np.isfinite(self.lead_s) and 0 <= self.lead_s <= 10.0):
            raise ReplayInputError(f"--lead-ms must be in [0, 10000] ms, got {self.lead_s * 1000:g}")
        if not (np.isfinite(self.mount_height_m) and 0 < self.mount_height_m < 10.0):
            raise ReplayInputError(f"mount height must be metres in (0, 10), got {self.mount_height_m}")

    def nozzle(self, distance_m: float) -> Transform:
        """``base_link_T_nozzle`` of the nozzle at ``distance_m`` (its lever arm)."""
        return _lever_arm(float(distance_m))

    def heights(self, nozzle_points: FloatArray, body_T_nozzle: Transform) -> FloatArray:
        """Heights above the ground (m) of points in the nozzle frame."""
        return np.asarray(nozzle_points[:, 2] + self.mount_height_m + body_T_nozzle.translation[2])


def nozzle_heights(
    cloud: SliceCloud, distance_m: float, model: str, pose_spray: Pose, config: PrescriptionConfig
) -> FloatArray:
    """Heights above ground (m) of every point of the slice in the nozzle frame at ``pose_spray``.

    Only the height is needed, so only the third row of each part's
    :func:`~canopycorr.prescription.part_transforms` is applied; the same figures as
    :func:`~canopycorr.prescription.carry_to_nozzle` part by part (tested).
    """
    nozzle = config.nozzle(distance_m)
    if not cloud.parts:
        return np.zeros(0)
    rotations, positions = cloud.sense_poses
    rot, trans = part_transforms(model, rotations, positions, pose_spray, nozzle)
    offset = config.mount_height_m + nozzle.translation[2]
    z = [p.points_body @ rot[k, 2] + (trans[k, 2] + offset) for k, p in enumerate(cloud.parts)]
    return np.concatenate(z)


def prescribe_slice(
    cloud: SliceCloud,
    distance_m: float,
    model: str,
    pose_spray: Pose,
    t_arrive_s: float,
    config: PrescriptionConfig,
    *,
    pose_time_s: float | None = None,
) -> Prescription:
    """The slice's section rates for the nozzle at ``distance_m`` reaching it at ``t_arrive_s``.

    Every part is carried into the nozzle frame at ``pose_spray`` with ``model``; ``pose_time_s``
    (default the pose's own time) is the newest INS sample the pose came from.
    """
    heights = nozzle_heights(cloud, distance_m, model, pose_spray, config)
    return Prescription(
        row_start_m=cloud.row_start_m,
        row_end_m=cloud.row_end_m,
        distance_m=float(distance_m),
        model=model,
        t_arrive_s=float(t_arrive_s),
        pose_time_s=float(pose_spray.time_s if pose_time_s is None else pose_time_s),
        sections=section_rates(heights, config.slice_m, config.sections, config.table),
    )


__all__ = ["DEFAULT_MOUNT_HEIGHT_M", "PrescriptionConfig", "nozzle_heights", "prescribe_slice"]
