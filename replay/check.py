"""Golden regression check: replay a drive headless and compare its results with a golden file.

A golden file is JSON: the replay settings it was made with, the per-column tolerances, and the
results rows. ``check`` replays with the same settings, matches rows on (tree_id, distance_m,
model) and reports every value that drifted beyond its tolerance, every missing or extra row.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import polars as pl

from recorder.atomic import write_text
from replay.engine import ReplayConfig, run_replay
from replay.errors import ReplayError
from replay.reader import TimeRange
from replay.results import COLUMNS, KEY_COLUMNS, results_table

GOLDEN_VERSION = 1

#: Absolute tolerance per column. Angles come from interpolated INS (deterministic to float
#: rounding), areas from concave hulls (sensitive to single boundary points), errors in metres.
TOLERANCES: dict[str, float] = {
    "t_ref": 1e-6,
    "d_roll_deg": 1e-6,
    "d_pitch_deg": 1e-6,
    "d_yaw_deg": 1e-6,
    "mean_abs_dx_m": 1e-6,
    "mean_abs_dy_m": 1e-6,
    "mean_abs_dz_m": 1e-6,
    "n_points": 0,
    "n_points_frame": 0,
    "area_scanned_m2": 1e-6,
    "area_corrected_m2": 1e-6,
    "area_intersection_m2": 1e-6,
    "offtarget_pct": 1e-4,
    "error_uncorrected_m": 1e-6,
    "error_corrected_m": 1e-6,
}


class GoldenFileError(ReplayError):
    """A golden file that is missing, not JSON or not in the expected layout."""


@dataclass(frozen=True)
class Drift:
    """One difference between the replay and the golden file."""

    key: tuple[Any, ...]
    column: str
    golden: Any
    actual: Any
    tolerance: float | None

    def line(self) -> str:
        tree, dist, model = self.key
        tol = "" if self.tolerance is None else f"{self.tolerance:g}"
        golden, actual = _fmt(self.golden), _fmt(self.actual)
        return f"{tree:>5} {dist:>6.2f} {model:>6} {self.column:<22} {golden:>14} {actual:>14} {tol:>8}"


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def config_to_json(config: ReplayConfig) -> dict[str, Any]:
    return {
        "models": list(config.models),
        "distances_m": list(config.distances_m),
        "start_s": config.window.start_s,
        "end_s": config.window.end_s,
        "deskew": config.deskew,
        "lidar_model": config.lidar_model,
        "distance_method": config.distance_method,
        "seed": config.seed,
        "boundary_thin_m": config.boundary_thin_m,
    }


def config_from_json(d: dict[str, Any], *, workers: int = 1) -> ReplayConfig:
    try:
        return ReplayConfig(
            models=tuple(d["models"]),
            distances_m=tuple(float(x) for x in d["distances_m"]),
            window=TimeRange(d.get("start_s"), d.get("end_s")),
            deskew=bool(d.get("deskew", False)),
            lidar_model=d.get("lidar_model"),
            distance_method=d.get("distance_method", "track"),
            seed=int(d.get("seed", 0)),
            boundary_thin_m=None if d.get("boundary_thin_m") is None else float(d["boundary_thin_m"]),
            workers=workers,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise GoldenFileError(f"golden replay settings are incomplete or invalid: {exc}") from exc


def golden_document(
    table: pl.DataFrame,
    config: ReplayConfig,
    *,
    n_scans: int,
    n_points: int,
    drive: dict[str, Any] | None = None,
) -> dict[str, Any]:
    return {
        "version": GOLDEN_VERSION,
        "drive": drive or {},
        "replay": config_to_json(config),
        "tolerances": TOLERANCES,
        "totals": {"scans": n_scans, "points": n_points, "rows": table.height},
        "rows": table.select(COLUMNS).to_dicts(),
    }


def load_golden(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise GoldenFileError(f"{p}: no such golden file (create it with --update)") from None
    except json.JSONDecodeError as exc:
        raise GoldenFileError(f"{p}: not JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    if not isinstance(doc, dict) or doc.get("version") != GOLDEN_VERSION or "rows" not in doc:
        raise GoldenFileError(
            f"{p}: not a version {GOLDEN_VERSION} golden file (needs version, replay, rows)"
        )
    return doc


def compare(golden: dict[str, Any], table: pl.DataFrame, totals: dict[str, int]) -> list[Drift]:
    """Every drift beyond tolerance, missing/extra row and changed total."""
    tolerances = {**TOLERANCES, **golden.get("tolerances", {})}
    drifts: list[Drift] = []
    for name, value in golden.get("totals", {}).items():
        if name in totals and totals[name] != value:
            drifts.append(Drift(("total", math.nan, ""), name, value, totals[name], 0))
    want = {tuple(r[k] for k in KEY_COLUMNS): r for r in golden["rows"]}
    have = {tuple(r[k] for k in KEY_COLUMNS): r for r in table.select(COLUMNS).to_dicts()}
    for key in sorted(set(want) - set(have), key=str):
        drifts.append(Drift(key, "(row)", "present", "missing", None))
    for key in sorted(set(have) - set(want), key=str):
        drifts.append(Drift(key, "(row)", "absent", "extra", None))
    for key in sorted(set(want) & set(have), key=str):
        g, a = want[key], have[key]
        for col, tol in tolerances.items():
            gv, av = g.get(col), a.get(col)
            if gv is None and av is None:
                continue
            if gv is None or av is None or abs(float(gv) - float(av)) > tol or math.isnan(float(av)):
                drifts.append(Drift(key, col, gv, av, tol))
    return drifts


def drift_report(drifts: list[Drift], limit: int = 40) -> str:
    head = f"{'tree':>5} {'dist':>6} {'model':>6} {'column':<22} {'golden':>14} {'actual':>14} {'tol':>8}"
    lines = [head, "-" * len(head)] + [d.line() for d in drifts[:limit]]
    if len(drifts) > limit:
        lines.append(f"... and {len(drifts) - limit} more")
    return "\n".join(lines)


@dataclass(frozen=True)
class CheckResult:
    drifts: list[Drift]
    rows: int
    updated: bool
    damaged: tuple[str, ...] = ()
    """Damaged chunks/records a recover-mode replay skipped (offset, time span lost)."""


def check_drive(
    drive: str | Path,
    golden_path: str | Path,
    *,
    update: bool = False,
    config: ReplayConfig | None = None,
    recover: bool = False,
    workers: int = 1,
    drive_info: dict[str, Any] | None = None,
) -> CheckResult:
    """Replay ``drive`` headless and compare with (or with ``update``, rewrite) the golden file.

    ``drive_info`` (with ``update``) records how the drive was made, e.g. the simulator's site and
    seed, so the golden file says what it is the golden of; without it, an updated golden file
    keeps the record it had.
    """
    gpath = Path(golden_path)
    if update:
        previous = load_golden(gpath) if gpath.exists() else None
        cfg = config
        if cfg is None:
            cfg = (
                config_from_json(previous["replay"], workers=workers)
                if previous is not None
                else ReplayConfig(workers=workers)
            )
        if drive_info is None and previous is not None:
            drive_info = previous.get("drive") or None
    else:
        golden = load_golden(gpath)
        cfg = config_from_json(golden["replay"], workers=workers)
    if recover:
        from dataclasses import replace

        cfg = replace(cfg, recover=True)
    out = run_replay(drive, cfg)
    table = results_table(out.outcomes)
    totals = {"scans": out.stats.scans, "points": out.stats.points, "rows": table.height}
    if update:
        doc = golden_document(
            table, cfg, n_scans=out.stats.scans, n_points=out.stats.points, drive=drive_info
        )
        write_text(gpath, json.dumps(doc, indent=1, sort_keys=False) + "\n")  # complete or untouched
        return CheckResult([], table.height, True, out.stats.damaged)
    return CheckResult(compare(golden, table, totals), table.height, False, out.stats.damaged)
