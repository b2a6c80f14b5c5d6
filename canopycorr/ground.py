"""Region-of-interest crop and MSAC ground-plane removal (steps 3 and 4 of the method).

MSAC (Torr & Zisserman 2000) is RANSAC with a bounded quadratic loss: a hypothesis plane scores
``sum(min(r_i^2, T^2))`` over all points, ``r_i`` the point-to-plane distance and ``T`` the
maximum distance. Lower is better. Unlike RANSAC's inlier count, inliers closer to the plane
score better, so among planes with similar support the tighter one wins.

Hypotheses are evaluated in batches (one matrix product scores a batch of candidate planes
against every point), the number of trials adapts to the best inlier ratio seen so far (stopping
once a clean sample has been drawn with the requested confidence), and the winner is refit by
least squares (SVD) on its inliers (kept only if it scores no worse and stays within the angle).

Defaults: 0.15 m maximum distance and a z reference normal (the study), at most 1000 trials at
99% confidence (as MATLAB's ``pcfitplane``, which the study's MATLAB processing offers), and a
10 deg maximum angle to the reference (``pcfitplane`` defaults to 5 deg; the body frame tilts a
little against the ground beside the row on uneven terrain).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from canopycorr.checks import as_coords, positive, readonly
from canopycorr.errors import ConfigError, EmptyCloudError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

GROUND_MAX_DISTANCE_M = 0.15
GROUND_MAX_ANGLE_DEG = 10.0
GROUND_MAX_ITERATIONS = 1000
GROUND_CONFIDENCE = 0.99
_BATCH = 64
_MAX_RESIDUALS = 4_000_000  # caps one batch's (N, B) residual matrix at 32 MB


@dataclass(frozen=True)
class Roi:
    """An axis-aligned box in base_link (metres); bounds are inclusive, ``lo < hi`` on each axis."""

    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]

    def __post_init__(self) -> None:
        for axis in ("x", "y", "z"):
            bounds = getattr(self, axis)
            if len(bounds) != 2:
                raise ConfigError(f"Roi.{axis} must be (lo, hi), got {bounds!r}")
            lo, hi = float(bounds[0]), float(bounds[1])
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise ConfigError(f"Roi.{axis} must be finite with lo < hi, got {bounds!r}")
            object.__setattr__(self, axis, (lo, hi))

    def mask(self, points: ArrayLike) -> BoolArray:
        """Boolean (N,) mask of the points inside the box."""
        p = as_coords(points, "points", 3)
        (x0, x1), (y0, y1), (z0, z1) = self.x, self.y, self.z
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1) & (z >= z0) & (z <= z1)

    def crop(self, points: ArrayLike) -> FloatArray:
        """The (M, 3) points inside the box."""
        p = as_coords(points, "points", 3)
        return p[self.mask(p)]


#: The study's regions of interest per field site (method.md, step 3), in its method frame.
STUDY_ROIS: dict[str, Roi] = {
    "site1": Roi(x=(-1.0, 0.5), y=(4.0, 6.0), z=(-2.0, 2.0)),
    "site2": Roi(x=(-1.0, 0.0), y=(2.0, 4.0), z=(-2.0, 2.0)),
    "site3": Roi(x=(-0.5, 1.0), y=(-3.75, -1.75), z=(-2.0, 2.0)),
}


@dataclass(frozen=True, eq=False)
class PlaneFit:
    """A fitted plane ``normal . p + offset = 0`` (unit normal, oriented along the reference).

    ``inliers`` marks the points within ``max_distance_m`` of the final (refit) plane; ``score``
    is the MSAC cost of that plane, ``sum(min(r^2, T^2))`` over all points (m^2).
    """

    normal: FloatArray
    offset: float
    inliers: BoolArray
    score: float
    n_inliers: int
    rms_residual_m: float
    angle_to_reference_deg: float
    iterations: int
    max_distance_m: float

    def distances(self, points: ArrayLike) -> FloatArray:
        """Signed point-to-plane distances (positive on the normal's side)."""
        p = as_coords(points, "points", 3)
        return p @ self.normal + self.offset


def _planes_from_samples(p: FloatArray, idx: NDArray[np.intp]) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Unit normals (B, 3), offsets (B,) and a validity mask of the planes through sample triples."""
    a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    valid = norm > 1e-12
    n = n / np.where(valid, norm, 1.0)[:, None]
    return n, -np.einsum("ij,ij->i", n, a), valid


def _required_trials(inlier_ratio: float, confidence: float, max_trials: int) -> int:
    """Trials needed to draw one all-inlier triple with ``confidence`` (Fischler & Bolles)."""
    w3 = inlier_ratio**3
    if confidence >= 1.0 or w3 <= 0.0:
        return max_trials
    if w3 >= 1.0:
        return 1
    return min(max_trials, max(1, math.ceil(math.log(1.0 - confidence) / math.log(1.0 - w3))))


def _lsq_plane(p: FloatArray) -> tuple[FloatArray, float]:
    """Least-squares plane (total least squares via SVD) through (M >= 3) points."""
    centroid = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - centroid, full_matrices=False)
    n = vt[-1]
    return n, -float(n @ centroid)


def fit_ground_msac(
    points: ArrayLike,
    *,
    max_distance: float = GROUND_MAX_DISTANCE_M,
    reference_normal: ArrayLike = (0.0, 0.0, 1.0),
    max_angle_deg: float = GROUND_MAX_ANGLE_DEG,
    iterations: int = GROUND_MAX_ITERATIONS,
    confidence: float = GROUND_CONFIDENCE,
    seed: int | np.random.Generator = 0,
) -> PlaneFit:
    """Fit the ground plane of (N, 3) points by MSAC; see the module docstring.

    Only hypotheses whose normal lies within ``max_angle_deg`` of ``reference_normal`` (either
    sign) are scored. ``iterations`` caps the number of sampled triples; sampling stops earlier
    once ``confidence`` is reached for the best inlier ratio so far (``confidence=1`` always runs
    the full count). ``seed`` makes the result reproducible.
    """
    p = as_coords(points, "points", 3, min_rows=3)
    threshold = positive(max_distance, "max_distance")
    ref = np.asarray(reference_normal, dtype=np.float64).reshape(-1)
    if ref.shape != (3,) or not np.isfinite(ref).all() or np.linalg.norm(ref) == 0.0:
        raise ConfigError(f"reference_normal must be a finite non-zero 3-vector, got {reference_normal!r}")
    ref = ref / np.linalg.norm(ref)
    angle = float(max_angle_deg)
    if not 0.0 < angle <= 90.0:
        raise ConfigError(f"max_angle_deg must be in (0, 90], got {max_angle_deg!r}")
    if int(iterations) < 1:
        raise ConfigError(f"iterations must be >= 1, got {iterations!r}")
    if not 0.0 < float(confidence) <= 1.0:
        raise ConfigError(f"confidence must be in (0, 1], got {confidence!r}")
    max_trials = int(iterations)
    cos_max = math.cos(math.radians(angle))
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    n_pts = p.shape[0]
    t2 = threshold * threshold

    best_score = math.inf
    best: tuple[FloatArray, float] | None = None
    needed = max_trials
    trials = 0
    while trials < needed:
        batch = min(_BATCH, needed - trials, max(1, _MAX_RESIDUALS // n_pts))
        idx = _triples(rng, n_pts, batch)
        trials += batch
        normals, offsets, valid = _planes_from_samples(p, idx)
        valid &= np.abs(normals @ ref) >= cos_max
        if not valid.any():
            continue
        normals, offsets = normals[valid], offsets[valid]
        r = p @ normals.T + offsets  # (N, B) residuals of every point to every candidate
        r *= r
        np.minimum(r, t2, out=r)
        scores = r.sum(axis=0)
        k = int(np.argmin(scores))
        if scores[k] < best_score:
            best_score = float(scores[k])
            best = (normals[k], float(offsets[k]))
            n_in = int(np.count_nonzero(r[:, k] < t2))
            needed = max(trials, _required_trials(n_in / n_pts, float(confidence), max_trials))
    if best is None:
        raise EmptyCloudError(
            f"no plane within {angle} deg of the reference normal {ref.tolist()} could be sampled "
            f"from {n_pts} points in {trials} trials"
        )

    normal, offset = best
    inliers = np.abs(p @ normal + offset) <= threshold
    if np.count_nonzero(inliers) >= 3:
        n_ref, d_ref = _lsq_plane(p[inliers])
        if abs(float(n_ref @ ref)) >= cos_max:
            refit_inliers = np.abs(p @ n_ref + d_ref) <= threshold
            refit_score = float(np.minimum((p @ n_ref + d_ref) ** 2, t2).sum())
            if refit_score <= best_score:
                normal, offset, inliers, best_score = n_ref, d_ref, refit_inliers, refit_score
    if float(normal @ ref) < 0.0:
        normal, offset = -normal, -offset
    residuals = p[inliers] @ normal + offset
    return PlaneFit(
        normal=readonly(np.array(normal, dtype=np.float64)),
        offset=float(offset),
        inliers=readonly(inliers),
        score=float(np.minimum((p @ normal + offset) ** 2, t2).sum()),
        n_inliers=int(np.count_nonzero(inliers)),
        rms_residual_m=float(np.sqrt(np.mean(residuals**2))) if residuals.size else 0.0,
        angle_to_reference_deg=float(np.degrees(np.arccos(np.clip(normal @ ref, -1.0, 1.0)))),
        iterations=trials,
        max_distance_m=threshold,
    )


def _triples(rng: np.random.Generator, n: int, batch: int) -> NDArray[np.intp]:
    """``batch`` triples of distinct indices in [0, n), uniformly (redraws the rare collisions)."""
    idx = rng.integers(0, n, size=(batch, 3))
    while True:
        dup = (idx[:, 0] == idx[:, 1]) | (idx[:, 0] == idx[:, 2]) | (idx[:, 1] == idx[:, 2])
        if not dup.any():
            return idx.astype(np.intp)
        idx[dup] = rng.integers(0, n, size=(int(dup.sum()), 3))


def remove_ground(
    points: ArrayLike,
    *,
    max_distance: float = GROUND_MAX_DISTANCE_M,
    reference_normal: ArrayLike = (0.0, 0.0, 1.0),
    max_angle_deg: float = GROUND_MAX_ANGLE_DEG,
    iterations: int = GROUND_MAX_ITERATIONS,
    confidence: float = GROUND_CONFIDENCE,
    seed: int | np.random.Generator = 0,
) -> tuple[FloatArray, PlaneFit]:
    """Fit the ground by MSAC and drop its inliers: returns (canopy points (M, 3), the fit)."""
    p = as_coords(points, "points", 3, min_rows=3)
    fit = fit_ground_msac(
        p,
        max_distance=max_distance,
        reference_normal=reference_normal,
        max_angle_deg=max_angle_deg,
        iterations=iterations,
        confidence=confidence,
        seed=seed,
    )
    return p[~fit.inliers], fit
