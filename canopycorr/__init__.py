"""canopycorr: LiDAR canopy correction for orchard sprayers on uneven terrain (the method library).

Pure functions and frozen records, numpy in, numpy out: the study's correction model and exact
SO(3)/rigid ones, the INS timeline, ROI crop and MSAC ground removal, trees along a row, density
maps, MATLAB-style boundaries and the off-target area, and the per-tree pipeline.
"""

from __future__ import annotations

from canopycorr.boundary import OffTarget, alpha_shape, boundary_polygon, offtarget, thin_points
from canopycorr.correction import MODEL_NAMES, Pose, correct, correct_points, relative_rotation
from canopycorr.density import (
    CELL_SIZE_M,
    DensityGrid,
    DensityMap,
    count_difference,
    density_map,
    observed_cells,
    shared_grid,
)
from canopycorr.errors import (
    CanopycorrError,
    ConfigError,
    EmptyCloudError,
    InsGapError,
    InsTimelineError,
    InvalidPointsError,
    NonMonotonicTimeError,
    OutOfCoverageError,
)
from canopycorr.frames import Transform, attitude_to_matrix, matrix_to_attitude, nozzle_lever_arm, study_mount
from canopycorr.geodesy import LocalTangentPlane
from canopycorr.ground import STUDY_ROIS, PlaneFit, Roi, fit_ground_msac, remove_ground
from canopycorr.pipeline import (
    STUDY_DISTANCES_M,
    PipelineConfig,
    TreeFrame,
    TreeResult,
    process_tree,
    process_trees,
)
from canopycorr.timeline import InsTimeline
from canopycorr.trees import TreeSpan, assign_trees, find_trees, reference_scan_index

__version__ = "0.1.0"

__all__ = [
    "CELL_SIZE_M",
    "MODEL_NAMES",
    "STUDY_DISTANCES_M",
    "STUDY_ROIS",
    "CanopycorrError",
    "ConfigError",
    "DensityGrid",
    "DensityMap",
    "EmptyCloudError",
    "InsGapError",
    "InsTimeline",
    "InsTimelineError",
    "InvalidPointsError",
    "LocalTangentPlane",
    "NonMonotonicTimeError",
    "OffTarget",
    "OutOfCoverageError",
    "PipelineConfig",
    "PlaneFit",
    "Pose",
    "Roi",
    "Transform",
    "TreeFrame",
    "TreeResult",
    "TreeSpan",
    "__version__",
    "alpha_shape",
    "assign_trees",
    "attitude_to_matrix",
    "boundary_polygon",
    "correct",
    "correct_points",
    "count_difference",
    "density_map",
    "find_trees",
    "fit_ground_msac",
    "matrix_to_attitude",
    "nozzle_lever_arm",
    "observed_cells",
    "offtarget",
    "process_tree",
    "process_trees",
    "reference_scan_index",
    "relative_rotation",
    "remove_ground",
    "shared_grid",
    "study_mount",
    "thin_points",
]
