"""Score predictions against a simulated drive's ground truth (``/truth/pose``).

The true position of a measured canopy point in the nozzle frame: take the point as the LiDAR
measured it (base_link at its own firing time), map it to the world with the TRUE base_link pose
at that time, then into the TRUE nozzle frame at the true nozzle-pass time. The true nozzle-pass
time for distance d is when the true track has advanced d metres past the true position at the
reference time, i.e. when the nozzle (d behind base_link) reaches the place the sensor sensed
from; the correction models predict that same moment from the INS (``time_after``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from canopycorr.boundary import boundary_polygon, offtarget
from canopycorr.errors import CanopycorrError
from canopycorr.frames import Transform
from replay.errors import ReplayError

FloatArray = NDArray[np.float64]


class TruthCoverageError(ReplayError):
    """A truth query outside the span of ``/truth/pose``."""


@dataclass(frozen=True, eq=False)
class TruthPoses:
    """Interpolable true base_link poses: slerp for rotation, linear for position."""

    t_s: FloatArray
    rotation: FloatArray
    translation: FloatArray

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=np.float64)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("truth poses need at least 2 strictly increasing times")
        step = np.linalg.norm(np.diff(self.translation, axis=0), axis=1)
        object.__setattr__(self, "_s", np.concatenate([[0.0], np.cumsum(step)]))

    def _check(self, t: FloatArray) -> None:
        if t.size and (t.min() < self.t_s[0] or t.max() > self.t_s[-1]):
            raise TruthCoverageError(
                f"truth query {t.min():.6f}..{t.max():.6f} s outside /truth/pose "
                f"{self.t_s[0]:.6f}..{self.t_s[-1]:.6f} s"
            )

    def poses(self, t: FloatArray, *, step_s: float | None = None) -> tuple[FloatArray, FloatArray]:
        """(R (N,3,3), p (N,3)) at times t; slerp once per unique time, or per node of a
        ``step_s`` grid (each time takes its nearest node: at most ``step_s / 2`` off)."""
        q = np.asarray(t, dtype=np.float64).ravel()
        self._check(q)
        if step_s is None:
            nodes, inverse = np.unique(q, return_inverse=True)
        else:
            t0 = float(q.min())
            keys, inverse = np.unique(np.rint((q - t0) / step_s).astype(np.int64), return_inverse=True)
            nodes = np.clip(t0 + keys * step_s, self.t_s[0], self.t_s[-1])
        rot = self._slerp_at(nodes)
        pos = np.stack([np.interp(nodes, self.t_s, self.translation[:, j]) for j in range(3)], -1)
        return rot[inverse], pos[inverse]

    def _slerp_at(self, nodes: FloatArray) -> FloatArray:
        """Rotation matrices at sorted times inside the track, by scipy's Slerp over only the
        keyframes around them: each time takes the same pair of keyframes, the same fraction and
        so the same value, to the bit, as a Slerp over the whole track, at a cost that does not
        grow with the track's length."""
        t = self.t_s
        seg = np.searchsorted(t, nodes) - 1
        seg[nodes == t[0]] = 0
        seg = np.clip(seg, 0, t.size - 2)
        keys = np.unique(np.concatenate([seg, seg + 1]))
        slerp = Slerp(t[keys], Rotation.from_matrix(self.rotation[keys]))
        return np.asarray(slerp(nodes).as_matrix(), dtype=np.float64)

    def time_after(self, t0: float, d: float) -> float:
        """When the true track has advanced ``d`` metres past its position at ``t0``."""
        s = self._s  # type: ignore[attr-defined]
        self._check(np.array([t0]))
        target = float(np.interp(t0, self.t_s, s)) + d
        if target > s[-1]:
            raise TruthCoverageError(
                f"truth track ends {s[-1] - float(np.interp(t0, self.t_s, s)):.2f} m after t0"
            )
        return float(np.interp(target, s, self.t_s))


#: Grid for the truth poses at the points' firing times: one VLP-16 firing sequence (55.296 us),
#: so a point's pose is at most 28 us (35 um at 4.5 km/h) off its exact time.
TRUTH_STEP_S = 55.296e-6


def true_world_points(truth: TruthPoses, points_body: FloatArray, times_s: FloatArray) -> FloatArray:
    """Measured body points mapped to the world with the true pose at each firing time."""
    rot, pos = truth.poses(times_s, step_s=TRUTH_STEP_S)
    return np.einsum("nij,nj->ni", rot, points_body) + pos


def true_nozzle_points(
    truth: TruthPoses,
    points_body: FloatArray,
    times_s: FloatArray,
    t_ref_s: float,
    distance_m: float,
    body_T_nozzle: Transform,
    *,
    world: FloatArray | None = None,
) -> FloatArray:
    """True (N, 3) positions in the nozzle frame at the true pass time of measured body points.

    ``world`` (from :func:`true_world_points`) saves recomputing them for every distance.
    """
    truth.time_after(t_ref_s, distance_m)  # a pass beyond the truth track raises, naming it
    if world is None:
        world = true_world_points(truth, points_body, times_s)
    out = true_nozzle_points_at(truth, world, t_ref_s, [distance_m], [body_T_nozzle])[0]
    assert out is not None
    return out


def true_nozzle_points_at(
    truth: TruthPoses,
    world: FloatArray,
    t_ref_s: float,
    distances_m: Sequence[float],
    body_T_nozzles: Sequence[Transform],
) -> list[FloatArray | None]:
    """:func:`true_nozzle_points` for several distances at once (one slerp for all pass times);
    None where the truth track ends before the pass.

    The frame algebra is :class:`Transform`'s (compose, invert, apply), written out on arrays
    in the same order so the values are the same to the bit, without its per-call checks.
    """
    passes: list[float | None] = []
    for d in distances_m:
        try:
            passes.append(truth.time_after(t_ref_s, d))
        except TruthCoverageError:
            passes.append(None)
    known = [t for t in passes if t is not None]
    if not known:
        return [None] * len(passes)
    r_all, p_all = truth.poses(np.array(known))
    out: list[FloatArray | None] = []
    k = 0
    for t_pass, nozzle in zip(passes, body_T_nozzles, strict=True):
        if t_pass is None:
            out.append(None)
            continue
        r_pass, p_pass = np.array(r_all[k]), np.array(p_all[k])
        k += 1
        rot = np.array(r_pass @ nozzle.rotation)  # world_T_nozzle = world_T_body @ body_T_nozzle
        trans = np.array(r_pass @ nozzle.translation + p_pass)
        rt = rot.T  # its inverse, nozzle_T_world, applied to the world points
        inv_rot, inv_trans = np.array(rt), np.array(-rt @ trans)
        out.append(world @ inv_rot.T + inv_trans)
    return out


def mean_error(predicted: FloatArray, true: FloatArray) -> float:
    """Mean Euclidean distance between matching rows."""
    if predicted.shape != true.shape or predicted.shape[0] == 0:
        raise ValueError(f"prediction {predicted.shape} and truth {true.shape} must be equal, non-empty")
    return float(np.linalg.norm(predicted - true, axis=1).mean())


@dataclass(frozen=True)
class TruthScore:
    """One prediction scored against the true canopy in the nozzle frame at spraying time.

    Errors are mean point distances (m). Off-target shares (%) compare outlines drawn with the
    pipeline's boundary function and settings: ``offtarget_uncorrected_pct`` is the share of the
    scanned outline where the true canopy no longer is (what misses with no correction),
    ``offtarget_residual_pct`` the share of the model's predicted outline where the true canopy
    is not (what still misses after the correction).
    """

    error_uncorrected_m: float
    error_corrected_m: float
    offtarget_uncorrected_pct: float
    offtarget_residual_pct: float


def true_outline(true_points: FloatArray, shrink: float, thin_cell_m: float | None) -> FloatArray | None:
    """The true canopy's x-z outline in the nozzle frame (the same boundary as the pipeline's);
    None when the points hold no area (not scored, rather than a wrong figure)."""
    try:
        return boundary_polygon(true_points[:, [0, 2]], shrink, thin_cell_m=thin_cell_m)
    except CanopycorrError:
        return None


def score(
    scanned: FloatArray,
    predicted: FloatArray,
    polygon_scanned: FloatArray,
    polygon_predicted: FloatArray,
    true_points: FloatArray,
    polygon_true: FloatArray,
) -> TruthScore:
    """Errors and off-target shares of one prediction against the truth (:class:`TruthScore`)."""
    return TruthScore(
        error_uncorrected_m=mean_error(scanned, true_points),
        error_corrected_m=mean_error(predicted, true_points),
        offtarget_uncorrected_pct=offtarget(polygon_scanned, polygon_true).offtarget_pct,
        offtarget_residual_pct=offtarget(polygon_predicted, polygon_true).offtarget_pct,
    )
