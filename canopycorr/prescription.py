"""Spray prescriptions per nozzle section: canopy density of a row slice -> spray rate.

The row is cut into slices along the track (:data:`DEFAULT_SLICE_M`); each nozzle carries height
sections (:data:`DEFAULT_SECTIONS`, heights above the ground along the nozzle boom). When a
nozzle reaches a slice, the slice's canopy points, carried into the nozzle frame (a correction
model, or :data:`MODEL_NONE`), are binned by height; a section's density (points per m^2 of its
face, ``slice_m`` x section height) gives its rate through a :class:`RateTable`.

:func:`predict_pose` extrapolates the newest INS samples to a nozzle's predicted arrival (live
use); :func:`spray_score` scores sprayed section-slices against the true canopy (simulated
drives). docs/prescription.md describes the whole, with the calibration of
:data:`DEFAULT_RATE_TABLE`.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from canopycorr.checks import as_coords
from canopycorr.correction import MODEL_NAMES, MODEL_PAPER, MODEL_RIGID, MODEL_SO3, Pose, correct
from canopycorr.errors import ConfigError
from canopycorr.frames import Transform, matrix_to_attitude, rot_x, rot_y, rot_z, wrap_deg

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Slice length along the track (m).
DEFAULT_SLICE_M = 0.25
#: A prescription is due this long (s) before its nozzle arrives at the slice.
DEFAULT_LEAD_S = 0.100
#: INS samples to fit the velocities of a predicted pose over (:func:`predict_pose` ``window``):
#: at 50 Hz, 0.2 s. 100 ms ahead on the simulated drives the pose is then 9 mm and 0.10 deg off
#: (median), against 39 mm and 0.41 deg from the newest two samples, whose noise it extrapolates.
PREDICT_WINDOW = 10
#: The no-correction model: the nozzle passes exactly where the sensor was at sensing, so the
#: points keep their base_link coordinates (shifted only by the lever arm across and up).
MODEL_NONE = "none"
#: Every model a prescription may name: no correction first, then the correction models.
PRESCRIPTION_MODELS = (MODEL_NONE, *MODEL_NAMES)


@dataclass(frozen=True)
class Section:
    """One height section of a nozzle: heights above the ground along the nozzle boom (m),
    ``z_min_m`` included, ``z_max_m`` excluded."""

    z_min_m: float
    z_max_m: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.z_min_m) and np.isfinite(self.z_max_m) and self.z_min_m < self.z_max_m):
            raise ConfigError(
                f"section needs finite heights z_min_m < z_max_m, got {self.z_min_m}..{self.z_max_m}"
            )

    @property
    def height_m(self) -> float:
        return self.z_max_m - self.z_min_m


def sections_from_edges(edges_m: Sequence[float]) -> tuple[Section, ...]:
    """Sections between consecutive edges (m, strictly increasing): 0.5,1,...,3.5 gives six."""
    e = [float(v) for v in edges_m]
    if len(e) < 2 or any(not np.isfinite(v) for v in e) or any(b <= a for a, b in itertools.pairwise(e)):
        raise ConfigError(f"section edges must be two or more strictly increasing heights in m, got {e}")
    return tuple(Section(a, b) for a, b in itertools.pairwise(e))


#: Six sections of 0.5 m from 0.5 to 3.5 m above the ground.
DEFAULT_SECTIONS: tuple[Section, ...] = sections_from_edges([0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5])


def check_sections(sections: Sequence[Section]) -> tuple[Section, ...]:
    """The sections as a tuple, ascending and not overlapping, else :class:`ConfigError`."""
    s = tuple(sections)
    if not s:
        raise ConfigError("a nozzle needs at least one section")
    for a, b in itertools.pairwise(s):
        if b.z_min_m < a.z_max_m:
            raise ConfigError(
                "sections must ascend without overlap: "
                f"{a.z_min_m}..{a.z_max_m} m then {b.z_min_m}..{b.z_max_m} m"
            )
    return s


@dataclass(frozen=True)
class RateTable:
    """A section's canopy density (points per m^2 of section-slice face) -> spray rate (%).

    ``density_pts_m2`` are ascending thresholds: a density at or above threshold k (and below
    k + 1) gets ``rate_pct[k]``; below the first threshold the rate is 0 (no spray).
    """

    density_pts_m2: tuple[float, ...]
    rate_pct: tuple[float, ...]

    def __post_init__(self) -> None:
        d = tuple(float(v) for v in self.density_pts_m2)
        r = tuple(float(v) for v in self.rate_pct)
        if not d or len(d) != len(r):
            raise ConfigError(
                f"rate table needs equal, non-empty lists, got {len(d)} densities, {len(r)} rates"
            )
        if any(not np.isfinite(v) or v < 0 for v in d) or any(b <= a for a, b in itertools.pairwise(d)):
            raise ConfigError(f"rate table densities must be >= 0 and strictly ascending, got {d}")
        if any(not (0.0 < v <= 100.0) for v in r) or any(b < a for a, b in itertools.pairwise(r)):
            raise ConfigError(f"rate table rates must be in (0, 100] % and non-decreasing, got {r}")
        object.__setattr__(self, "density_pts_m2", d)
        object.__setattr__(self, "rate_pct", r)

    @property
    def canopy_threshold_pts_m2(self) -> float:
        """The density from which a section-slice holds canopy and is sprayed."""
        return self.density_pts_m2[0]

    def rates(self, density: ArrayLike) -> FloatArray:
        """The rate (%) for each density (any shape); NaN densities are refused."""
        q = np.asarray(density, dtype=np.float64)
        if np.isnan(q).any():
            raise ConfigError("rate lookup: density holds NaN")
        k = np.searchsorted(np.asarray(self.density_pts_m2), q, side="right") - 1
        table = np.concatenate([[0.0], np.asarray(self.rate_pct)])
        return np.asarray(table[k + 1], dtype=np.float64)


#: Calibrated on simulated site1 and site3 drives at 4.5 km/h, 300 rpm, the row 2.75 m away
#: (docs/prescription.md): a trellis wire alone gives 300-500 points per m^2, so a section-slice
#: holds canopy from 1000; 5000 and 10000 are about the thirds of the canopy cells' densities.
DEFAULT_RATE_TABLE = RateTable((1000.0, 5000.0, 10000.0), (30.0, 60.0, 100.0))


@dataclass(frozen=True)
class SectionRate:
    """One section's prescription: its heights (m), rate (%) and the density it came from."""

    z_min_m: float
    z_max_m: float
    rate_pct: float
    density_pts_m2: float


@dataclass(frozen=True)
class Prescription:
    """The rates of every section of one nozzle for one slice of the row."""

    row_start_m: float  # slice along-row start (m, the drive's along-row coordinate)
    row_end_m: float
    distance_m: float  # sensor-to-nozzle distance
    model: str  # "none" or a canopycorr.correction model name
    t_arrive_s: float  # nozzle arrival at row_start_m, device (INS) time, s
    pose_time_s: float  # device time of the newest INS sample the pose came from
    sections: tuple[SectionRate, ...]


@lru_cache(maxsize=32)
def _section_edges(sections: tuple[Section, ...]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(edges for the lookup, bottoms, tops) of checked sections."""
    secs = check_sections(sections)
    lo = np.array([s.z_min_m for s in secs])
    hi = np.array([s.z_max_m for s in secs])
    return np.concatenate([lo, [hi[-1]]]), lo, hi


def section_densities(heights_m: ArrayLike, slice_m: float, sections: Sequence[Section]) -> FloatArray:
    """Points per m^2 of each section's face (``slice_m`` x section height); (k,)."""
    h = np.asarray(heights_m, dtype=np.float64).ravel()
    if not (np.isfinite(slice_m) and slice_m > 0):
        raise ConfigError(f"slice length must be > 0 m, got {slice_m!r}")
    edges, lo, hi = _section_edges(tuple(sections))
    k = np.searchsorted(edges, h, side="right") - 1  # the section whose z_min is at or below h
    inside = (k >= 0) & (k < lo.size)
    inside[inside] &= h[inside] < hi[k[inside]]  # gaps between sections hold no section
    counts = np.bincount(k[inside], minlength=lo.size).astype(np.float64)
    return counts / (slice_m * (hi - lo))


def section_rates(
    heights_m: ArrayLike, slice_m: float, sections: Sequence[Section], table: RateTable
) -> tuple[SectionRate, ...]:
    """Each section's density and rate from the slice's canopy points' heights above ground (m)
    in the nozzle frame at arrival; heights outside every section are not counted."""
    dens = section_densities(heights_m, slice_m, sections)
    rates = table.rates(dens)
    return tuple(
        SectionRate(s.z_min_m, s.z_max_m, float(r), float(d))
        for s, r, d in zip(sections, rates, dens, strict=True)
    )


def carry_to_nozzle(
    model: str, points_body: ArrayLike, pose_sense: Pose, pose_spray: Pose, body_T_nozzle: Transform
) -> FloatArray:
    """Canopy points sensed in base_link, in the nozzle frame at spraying with ``model``; (N, 3).

    ``"none"`` takes the nozzle to pass where the sensor was at sensing: the points shifted by the
    lever arm across and up only (along the row the nozzle stands where the sensor stood).
    """
    if model == MODEL_NONE:
        p = as_coords(points_body, "points_body", 3)
        shift = np.array([0.0, body_T_nozzle.translation[1], body_T_nozzle.translation[2]])
        return p - shift
    if model not in MODEL_NAMES:
        raise ConfigError(f"unknown prescription model {model!r}; expected one of {PRESCRIPTION_MODELS}")
    return correct(model, points_body, pose_sense, pose_spray, body_T_nozzle)


def part_transforms(
    model: str,
    rotations_sense: ArrayLike,
    positions_sense: ArrayLike,
    pose_spray: Pose,
    body_T_nozzle: Transform,
) -> tuple[FloatArray, FloatArray]:
    """``nozzle(spray)_T_body(sense)`` for many sensing poses at once: (R (m, 3, 3), t (m, 3)).

    The same transforms :func:`carry_to_nozzle` applies (``p_nozzle = R @ p_body + t``), written
    out on arrays so that a slice holding points of many scans costs one pass, not one
    :class:`~canopycorr.frames.Transform` per scan. ``rotations_sense`` (m, 3, 3) are
    ``R_world_body`` at sensing, ``positions_sense`` (m, 3) their ENU positions.
    """
    r_sense = np.asarray(rotations_sense, dtype=np.float64).reshape(-1, 3, 3)
    p_sense = np.asarray(positions_sense, dtype=np.float64).reshape(-1, 3)
    m = r_sense.shape[0]
    if model == MODEL_NONE:
        shift = np.array([0.0, body_T_nozzle.translation[1], body_T_nozzle.translation[2]])
        return np.broadcast_to(np.eye(3), (m, 3, 3)).copy(), np.broadcast_to(-shift, (m, 3)).copy()
    r_spray = pose_spray.rotation
    if model == MODEL_SO3:
        return np.einsum("ji,mjk->mik", r_spray, r_sense), np.zeros((m, 3))
    if model == MODEL_PAPER:
        r0, p0, y0 = matrix_to_attitude(r_sense)
        r1, p1, y1 = pose_spray.attitude_deg
        d = np.deg2rad(wrap_deg(np.stack([r1 - r0, p1 - p0, y1 - y0], -1)))
        return rot_x(d[:, 0]) @ rot_y(d[:, 1]) @ rot_z(d[:, 2]), np.zeros((m, 3))
    if model == MODEL_RIGID:
        rot_wn = r_spray @ body_T_nozzle.rotation  # world_T_nozzle at spraying
        t_wn = r_spray @ body_T_nozzle.translation + pose_spray.translation
        return np.einsum("ji,mjk->mik", rot_wn, r_sense), (p_sense - t_wn) @ rot_wn
    raise ConfigError(f"unknown prescription model {model!r}; expected one of {PRESCRIPTION_MODELS}")


def predict_pose(
    t_s: ArrayLike, rotations: ArrayLike, positions: ArrayLike, t_query: float, *, window: int = 2
) -> Pose:
    """The pose at ``t_query`` with constant linear and angular velocity from the newest samples.

    ``t_s`` (k,) strictly increasing seconds, ``rotations`` (k, 3, 3) ``R_world_body``,
    ``positions`` (k, 3) ENU metres, k >= 2. With ``window`` 2 (the default) the body rate is the
    relative rotation of the last two samples, ``R_{k-1}^T R_k``, applied as a rotation vector
    scaled by time, and the velocity their difference; with more, both are fitted by least
    squares over the newest ``window`` samples (rotation vectors relative to the newest), which
    averages the samples' noise instead of extrapolating it. Exact for a constant body rate and
    constant velocity either way. ``t_query`` may lie before, between or after the samples.
    """
    t = np.asarray(t_s, dtype=np.float64).ravel()
    rot = np.asarray(rotations, dtype=np.float64)
    pos = as_coords(positions, "positions", 3)
    if t.size < 2 or rot.shape != (t.size, 3, 3) or pos.shape[0] != t.size:
        raise ConfigError(
            f"predict_pose needs k >= 2 matching samples, got times {t.shape}, rotations {rot.shape}, "
            f"positions {pos.shape}"
        )
    if not (np.isfinite(t).all() and np.isfinite(t_query)):
        raise ConfigError("predict_pose: sample or query time is NaN or inf")
    if int(window) < 2:
        raise ConfigError(f"predict_pose: window must be >= 2 samples, got {window!r}")
    n = min(int(window), t.size)
    t, rot, pos = t[-n:], rot[-n:], pos[-n:]
    if np.any(np.diff(t) <= 0):
        raise ConfigError(f"predict_pose: the newest {n} sample times must increase, got {t.tolist()}")
    r1 = rot[-1]
    if n == 2:
        f = (float(t_query) - t[1]) / (t[1] - t[0])
        step = Rotation.from_matrix(rot[0].T @ r1).as_rotvec()
        r_q = r1 @ Rotation.from_rotvec(step * f).as_matrix()
        p_q = pos[-1] + (pos[-1] - pos[-2]) * f
    else:
        tau = t - t[-1]
        design = np.stack([np.ones(n), tau], -1)
        rel = Rotation.from_matrix(np.einsum("ji,njk->nik", r1, rot)).as_rotvec()  # R_k^T R_i
        (c_rot, w), *_ = np.linalg.lstsq(design, rel, rcond=None)
        (c_pos, v), *_ = np.linalg.lstsq(design, pos, rcond=None)
        tq = float(t_query) - t[-1]
        r_q = r1 @ Rotation.from_rotvec(c_rot + w * tq).as_matrix()
        p_q = c_pos + v * tq
    # Re-orthonormalise: the product carries round-off the Pose check would refuse over time.
    u, _, vt = np.linalg.svd(r_q)
    return Pose(float(t_query), u @ vt, p_q)


@dataclass(frozen=True)
class SprayScore:
    """Sprayed section-slices against the true canopy; NaN where a share has no cells."""

    on_canopy_pct: float  # share of section-slices holding true canopy that got spray (rate > 0)
    on_air_pct: float  # share of sprayed section-slices with no true canopy
    canopy_cells: int
    sprayed_cells: int


def spray_score(sprayed: ArrayLike, canopy: ArrayLike) -> SprayScore:
    """Score boolean (n, k) arrays of section-slices: sprayed (rate > 0) and holding true canopy."""
    s = np.asarray(sprayed, dtype=bool)
    c = np.asarray(canopy, dtype=bool)
    if s.shape != c.shape:
        raise ConfigError(f"spray_score: sprayed {s.shape} and canopy {c.shape} differ in shape")
    n_canopy, n_sprayed = int(c.sum()), int(s.sum())
    hit = int((s & c).sum())
    on_canopy = 100.0 * hit / n_canopy if n_canopy else float("nan")
    on_air = 100.0 * (n_sprayed - hit) / n_sprayed if n_sprayed else float("nan")
    return SprayScore(on_canopy, on_air, n_canopy, n_sprayed)


__all__ = [
    "DEFAULT_LEAD_S",
    "DEFAULT_RATE_TABLE",
    "DEFAULT_SECTIONS",
    "DEFAULT_SLICE_M",
    "MODEL_NONE",
    "PREDICT_WINDOW",
    "PRESCRIPTION_MODELS",
    "Prescription",
    "RateTable",
    "Section",
    "SectionRate",
    "SprayScore",
    "carry_to_nozzle",
    "check_sections",
    "part_transforms",
    "predict_pose",
    "section_densities",
    "section_rates",
    "sections_from_edges",
    "spray_score",
]
