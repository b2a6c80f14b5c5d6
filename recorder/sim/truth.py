"""Ground truth of a simulated drive: poses, terrain, trees, and what each nozzle should see.

Times are UTC epoch seconds (float64), positions world ENU metres about :attr:`GroundTruth.origin`.
The row frame (s along the row, l to the left, z up) maps to the world by one rotation about z.
A tree is *sensed* when the LiDAR passes its trunk (same along-row position; the scan plane across
the row then cuts the tree), and *sprayed* from a nozzle ``d`` metres behind base_link when that
nozzle passes it (same along-row position); the
true canopy points in the nozzle frame at that moment are what a correction must predict.

The true canopy of a tree is its leaf voxels' centres (4 cm voxels): the crown sampled on a 4 cm
grid. A LiDAR leaf return falls anywhere inside its voxel, so it lies within the voxel's
half-diagonal (3.5 cm) of a canopy point, not on one. That is well below the centimetres to
metres a slope correction moves points; to score a correction point by point, map each measured
point through the true poses at its own firing time instead (what the replay does with
``/truth/pose``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from canopycorr.geodesy import LocalTangentPlane
from recorder.errors import RecorderError
from recorder.sim.clocks import Clocks
from recorder.sim.config import SimConfig
from recorder.sim.vehicle import Drive
from recorder.sim.world import Orchard, TreeSpec

FloatArray = NDArray[np.float64]
TRUTH_KEYS = ("config", "origin", "row_bearing_deg", "trees", "distances_m")


class TruthError(RecorderError):
    """A truth query that cannot be answered (unknown tree, time outside the drive)."""


@dataclass(frozen=True)
class TrueTree:
    """One tree position of the target row."""

    tree_id: int
    present: bool
    position_world: FloatArray  # trunk base, ENU
    along_row_m: float
    lateral_m: float
    height_m: float
    width_m: float


class GroundTruth:
    """Query the truth of one drive; rebuilt exactly from its :class:`SimConfig`."""

    def __init__(self, config: SimConfig, drive: Drive, orchard: Orchard, clocks: Clocks) -> None:
        self.config = config
        self._drive = drive
        self._orchard = orchard
        self._clocks = clocks
        self.origin = LocalTangentPlane(config.origin_lat_deg, config.origin_lon_deg, config.origin_alt_m)
        self.q = drive.q_world_row
        self.row_bearing_deg = drive.bearing_deg
        self.t_start_s = clocks.start_ns * 1e-9
        self.t_end_s = self.t_start_s + config.duration_s

    @cached_property
    def _coarse_track(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Row-frame body poses every 20 ms over the simulated span, for pass-time searches."""
        t = self._drive.t_grid[::20]
        rot, pos = self._drive.poses_row(t)
        return t, rot, pos

    @property
    def row_direction(self) -> FloatArray:
        """Unit ENU vector along the row, in the direction of travel."""
        return self.q[:, 0].copy()

    def row_to_world(self, p_row: FloatArray) -> FloatArray:
        return np.asarray(p_row, dtype=np.float64) @ self.q.T

    def world_to_row(self, p_world: FloatArray) -> FloatArray:
        return np.asarray(p_world, dtype=np.float64) @ self.q

    def _t_rel(self, t_s: FloatArray) -> FloatArray:
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64)) - self.t_start_s
        grid = self._drive.t_grid
        if np.any(t < grid[0]) or np.any(t > grid[-1]):
            raise TruthError(
                f"truth queried at {float(t.min()):.3f}..{float(t.max()):.3f} s after the start; "
                f"covered: {grid[0]:.1f}..{grid[-1]:.1f} s"
            )
        return t

    def body_poses(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(R_world_body (N,3,3), base_link position (N,3)) at UTC seconds ``t_s``."""
        return self._drive.poses_world(self._t_rel(t_s))

    def lidar_poses(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """World pose of the velodyne frame."""
        rot, pos = self.body_poses(t_s)
        mount = self.config.body_T_lidar
        return rot @ mount.rotation, pos + rot @ mount.translation

    def nozzle_poses(self, t_s: FloatArray, distance_m: float) -> tuple[FloatArray, FloatArray]:
        """World pose of the nozzle ``distance_m`` behind base_link (axes parallel to base_link)."""
        rot, pos = self.body_poses(t_s)
        return rot, pos + rot @ np.array([-distance_m, 0.0, 0.0])

    def terrain_height(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """Ground height (world z) at world (x, y)."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        s = self.q[0, 0] * x + self.q[1, 0] * y
        lat = self.q[0, 1] * x + self.q[1, 1] * y
        return self._drive.terrain.height_at(s, lat)

    def _tree_spec(self, tree_id: int) -> TreeSpec:
        trees = self._orchard.trees
        if not 0 <= tree_id < len(trees):
            raise TruthError(f"tree {tree_id} not in this drive (0..{len(trees) - 1})")
        return trees[tree_id]

    @cached_property
    def trees(self) -> list[TrueTree]:
        """Target-row trees (absent ones included, ``present=False``)."""
        out = []
        for t in self._orchard.trees:
            g = float(self._drive.terrain.height_at(np.array([t.s]), np.array([t.lat]))[0])
            out.append(
                TrueTree(
                    t.index,
                    t.present,
                    self.row_to_world(np.array([t.s, t.lat, g])),
                    t.s,
                    t.lat,
                    t.height_m,
                    t.width_m,
                )
            )
        return out

    @property
    def reference_tree(self) -> int:
        return self.config.reference_tree

    def canopy_points_world(self, tree_id: int) -> FloatArray:
        """Centres of the tree's 4 cm leaf voxels, world ENU (N, 3); empty for a missing tree."""
        spec = self._tree_spec(tree_id)
        half = spec.width_m
        return self.row_to_world(
            self._orchard.target_leaves.voxels_of(tree_id + 1, spec.s - half, spec.s + half)
        )

    def canopy_points_body(self, tree_id: int, t_s: float) -> FloatArray:
        """The tree's canopy in base_link at time ``t_s``."""
        rot, pos = self.body_poses(np.array([t_s]))
        return (self.canopy_points_world(tree_id) - pos[0]) @ rot[0]

    def _along_row_time(self, s_target: float, offset_body: FloatArray) -> float:
        """First time the body point ``offset_body`` reaches along-row ``s_target``."""
        t, rot, pos = self._coarse_track
        s = pos[:, 0] + rot[:, 0, :] @ offset_body
        if not s[0] <= s_target <= s[-1]:
            raise TruthError(f"along-row position {s_target:.2f} m never reached in the simulated span")
        k = int(np.searchsorted(s, s_target))
        tk = float(np.interp(s_target, s[k - 1 : k + 1], t[k - 1 : k + 1]))
        for _ in range(3):  # secant refinement on the exact pose
            r2, p2 = self._drive.poses_row(np.array([tk, tk + 1e-3]))
            s2 = p2[:, 0] + r2[:, 0, :] @ offset_body
            rate = (s2[1] - s2[0]) / 1e-3
            tk -= (s2[0] - s_target) / rate
        return self.t_start_s + tk

    def sensing_time(self, tree_id: int) -> float:
        """UTC seconds when the LiDAR's along-row position equals the trunk's."""
        spec = self._tree_spec(tree_id)
        return self._along_row_time(spec.s, np.asarray(self.config.mount_translation, dtype=np.float64))

    def nozzle_pass_time(self, tree_id: int, distance_m: float) -> float:
        """UTC seconds when the nozzle ``distance_m`` behind base_link passes the tree's trunk."""
        spec = self._tree_spec(tree_id)
        return self._along_row_time(spec.s, np.array([-distance_m, 0.0, 0.0]))

    def canopy_points_nozzle(self, tree_id: int, distance_m: float) -> tuple[float, FloatArray]:
        """(pass time, the tree's true canopy in the nozzle frame at that time)."""
        t = self.nozzle_pass_time(tree_id, distance_m)
        rot, pos = self.nozzle_poses(np.array([t]), distance_m)
        return t, (self.canopy_points_world(tree_id) - pos[0]) @ rot[0]

    def sensed_trees(self) -> list[int]:
        """Present trees whose sensing time falls inside the drive."""
        out = []
        for tree in self.trees:
            if not tree.present:
                continue
            try:
                t = self.sensing_time(tree.tree_id)
            except TruthError:
                continue
            if self.t_start_s <= t <= self.t_end_s:
                out.append(tree.tree_id)
        return out

    def to_metadata(self) -> dict[str, str]:
        """Metadata record values: the config (to rebuild everything) plus a readable tree table."""
        trees = []
        for tid in self.sensed_trees():
            tree = self.trees[tid]
            passes = {}
            for d in self.config.distances_m:
                try:
                    passes[f"{d:.2f}"] = self.nozzle_pass_time(tid, d)
                except TruthError:
                    continue
            trees.append(
                {
                    "tree_id": tid,
                    "along_row_m": tree.along_row_m,
                    "position_world": [float(v) for v in tree.position_world],
                    "sensing_time_s": self.sensing_time(tid),
                    "nozzle_pass_time_s": passes,
                }
            )
        return {
            "config": self.config.to_json(),
            "origin": json.dumps([self.origin.lat0_deg, self.origin.lon0_deg, self.origin.alt0_m]),
            "row_bearing_deg": repr(self.row_bearing_deg),
            "distances_m": json.dumps(list(self.config.distances_m)),
            "trees": json.dumps(trees),
        }

    @classmethod
    def of_config(cls, config: SimConfig) -> GroundTruth:
        """The truth of the drive ``config`` describes, built from its parts as the drive builds them."""
        drive = Drive(config)
        return cls(config, drive, Orchard(config, drive.terrain, drive.s_lo, drive.s_hi), Clocks(config))

    @classmethod
    def from_metadata(cls, values: dict[str, str]) -> GroundTruth:
        """Rebuild the truth from :meth:`to_metadata`'s record; checks it matches what was stored."""
        missing = [k for k in TRUTH_KEYS if k not in values]
        if missing:
            raise TruthError(f"truth metadata lacks keys {missing}")
        truth = cls.of_config(SimConfig.from_json(values["config"]))
        stored = float(values["row_bearing_deg"])
        if abs(stored - truth.row_bearing_deg) > 1e-9:
            raise TruthError(
                f"truth metadata row bearing {stored} != rebuilt {truth.row_bearing_deg}: "
                "the file was written by a different simulator version"
            )
        return truth
