"""The true canopy of a slice when each nozzle passes it (simulated drives).

The slice's measured points are placed in the world with the TRUE pose at each firing time (as
:func:`replay.truth.true_world_points` does, on a coarser time grid), then carried into the TRUE
nozzle frame at the true arrival: when the true track has advanced ``d`` past where it was as
the sensor reached the slice's start (:meth:`replay.truth.TruthPoses.time_after`), the same
definition the per-tree scores use. Their heights, binned into the sections, give each
section-slice's true density; it holds true canopy when that density reaches the rate table's
first threshold.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from canopycorr.errors import CanopycorrError
from canopycorr.prescription import section_densities
from canopycorr.timeline import InsTimeline
from replay.prescribe import PrescriptionConfig
from replay.slices import SliceCloud
from replay.truth import TruthCoverageError, TruthPoses, true_nozzle_points_at
from replay.truth_window import TruthWindow

FloatArray = NDArray[np.float64]

#: The grid (s) of the true poses at the points' firing times: each point takes the nearest node,
#: at most 0.5 ms (0.6 mm at 4.5 km/h) off; a section is 0.5 m high. The per-tree scores use one
#: firing sequence (:data:`replay.truth.TRUTH_STEP_S`): they compare points, not cells.
TRUTH_STEP_S = 1e-3


def true_section_densities(
    window: TruthWindow,
    cloud: SliceCloud,
    timeline: InsTimeline,
    distances_m: Sequence[float],
    config: PrescriptionConfig,
) -> dict[float, FloatArray] | str:
    """Per distance, the true density of every section (points/m^2); a reason when the truth
    cannot say (the slice before the track's start, outside ``/truth/pose``)."""
    if not cloud.parts:
        return "slices without points"
    try:
        t_row = float(timeline.time_at_distance(cloud.row_start_m))
    except CanopycorrError:
        return "slices not scored: the sensor never reached their start on the INS track"
    raw = np.concatenate([p.measured for p in cloud.parts])
    times = np.concatenate([p.times_s for p in cloud.parts])
    span = window.span(min(float(times.min()), t_row), t_row, max(distances_m))
    if span is None:
        return "slices not scored: no truth poses around them"
    try:
        poses = TruthPoses(span.t_s, span.rotation, span.translation)
        rot, pos = poses.poses(times, step_s=TRUTH_STEP_S)
        world = np.einsum("nij,nj->ni", rot, raw) + pos
    except (TruthCoverageError, ValueError):
        return "slices not scored: their points lie outside /truth/pose"
    nozzles = [config.nozzle(d) for d in distances_m]
    out: dict[float, FloatArray] = {}
    for d, nozzle, pts in zip(
        distances_m, nozzles, true_nozzle_points_at(poses, world, t_row, distances_m, nozzles), strict=True
    ):
        if pts is not None:
            out[d] = section_densities(config.heights(pts, nozzle), config.slice_m, config.sections)
    return out


__all__ = ["true_section_densities"]
