"""Golden regression check: replay a drive headless and compare its results with a golden file.

A golden file is JSON: the software version, the replay settings it was made with, the drive's
identity (:mod:`replay.drive_id`), the per-column tolerances and the results rows (times as UTC
epoch seconds). ``check`` replays with the golden file's settings, or with the options given,
and reports a settings difference before comparing any value (values made with other settings
differ for that reason, not by drift); then it matches rows on (tree_id, distance_m, model) and
reports every value that drifted beyond its tolerance, every missing or extra row. A results
file written earlier can be checked in place of a replay (its parquet metadata holds its
settings).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import polars as pl

from recorder.atomic import write_text
from replay.drive_id import drive_identity, same_drive
from replay.engine import ReplayConfig, run_replay
from replay.errors import ReplayError
from replay.results import COLUMNS, KEY_COLUMNS, METADATA_KEY, epoch_seconds, read_results, results_table
from replay.settings import (
    SettingsError,
    config_from_json,
    config_to_json,
    method_to_json,
    provenance,
    settings_difference,
)
from replay.source import DriveSource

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
    "t_spray": 1e-6,
    "tree_row_m": 1e-6,
    "tree_east_m": 1e-6,
    "tree_north_m": 1e-6,
    "tree_lat_deg": 1e-11,
    "tree_lon_deg": 1e-11,
    "roll_ref_deg": 1e-6,
    "pitch_ref_deg": 1e-6,
    "yaw_ref_deg": 1e-6,
    "roll_spray_deg": 1e-6,
    "pitch_spray_deg": 1e-6,
    "yaw_spray_deg": 1e-6,
    "offtarget_uncorrected_pct": 1e-4,
    "offtarget_residual_pct": 1e-4,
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


def golden_document(
    table: pl.DataFrame,
    config: ReplayConfig,
    *,
    n_scans: int,
    n_points: int,
    drive: dict[str, Any] | None = None,
    identity: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The golden file of a results table: ``drive`` is how the drive was made (e.g. the
    simulator's site and seed), ``identity`` which file it is (:func:`drive_identity`)."""
    record = dict(drive or {})
    if identity is not None:
        record["identity"] = identity
    return {
        "version": GOLDEN_VERSION,
        "software": provenance(config, {})["software"],
        "drive": record,
        "replay": config_to_json(config),
        "method": method_to_json(config),
        "tolerances": TOLERANCES,
        "totals": {"scans": n_scans, "points": n_points, "rows": table.height},
        "rows": golden_rows(table),
    }


def golden_rows(table: pl.DataFrame) -> list[dict[str, Any]]:
    """The table's rows as golden file rows: every column, times as UTC epoch seconds."""
    return epoch_seconds(table.select([c for c in COLUMNS if c in table.columns])).to_dicts()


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
    have = {tuple(r[k] for k in KEY_COLUMNS): r for r in golden_rows(table)}
    for key in sorted(set(want) - set(have), key=str):
        drifts.append(Drift(key, "(row)", "present", "missing", None))
    for key in sorted(set(have) - set(want), key=str):
        drifts.append(Drift(key, "(row)", "absent", "extra", None))
    for key in sorted(set(want) & set(have), key=str):
        g, a = want[key], have[key]
        for col, tol in tolerances.items():
            if col not in g:
                continue  # a column the golden file was made before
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
    """What a check found: settings that differ (compared first: no values are compared then),
    value drifts, and a note when the drive is not the one the golden file was made from."""

    drifts: list[Drift]
    rows: int
    updated: bool
    settings: tuple[str, ...] = ()
    drive_note: str | None = None
    damaged: tuple[str, ...] = ()
    """Damaged chunks/records a recover-mode replay skipped (offset, time span lost)."""


def _drive_note(golden: dict[str, Any], identity: dict[str, Any] | None) -> str | None:
    want = golden.get("drive", {}).get("identity")
    if want is None or identity is None or same_drive(want, identity):
        return None
    return (
        f"golden file was made from {want.get('file')} ({want.get('size_bytes')} bytes, sha256 "
        f"{str(want.get('sha256'))[:12]}), this is {identity.get('file')} ({identity.get('size_bytes')} "
        f"bytes, sha256 {str(identity.get('sha256'))[:12]})"
    )


def check_drive(
    drive: str | Path | DriveSource,
    golden_path: str | Path,
    *,
    update: bool = False,
    config: ReplayConfig | None = None,
    options: dict[str, Any] | None = None,
    recover: bool = False,
    workers: int = 1,
    drive_info: dict[str, Any] | None = None,
) -> CheckResult:
    """Replay ``drive`` headless and compare with (or with ``update``, rewrite) the golden file.

    The replay's settings: ``config`` if given; else the golden file's (to make a new one, the
    defaults) with ``options`` (stored replay options, e.g. ``{"distances_m": [2.44]}``) over
    them. A check whose settings differ from the golden file's reports the difference and
    compares no values. ``drive_info`` (with ``update``) records how the drive was made, e.g. the
    simulator's site and seed; without it, an updated golden file keeps the record it had.
    A path is opened (once) only when the settings agree and the replay runs.
    """
    gpath = Path(golden_path)
    identity = drive_identity(drive.path if isinstance(drive, DriveSource) else drive)
    golden = None if update and not gpath.exists() else load_golden(gpath)
    base = config_to_json(ReplayConfig()) if golden is None else golden.get("replay", {})
    cfg = config if config is not None else _config({**base, **(options or {})}, workers)
    if update:
        if drive_info is None and golden is not None:
            drive_info = {k: v for k, v in golden.get("drive", {}).items() if k != "identity"} or None
    else:
        assert golden is not None
        differ = settings_difference(base, config_to_json(cfg))
        if differ:
            return CheckResult([], 0, False, tuple(differ), _drive_note(golden, identity))
    if recover:
        cfg = replace(cfg, recover=True)
    source = drive if isinstance(drive, DriveSource) else DriveSource.open(drive, recover=cfg.recover)
    out = run_replay(source, cfg)
    table = results_table(out.outcomes, out.timeline.origin if out.timeline is not None else None)
    totals = {"scans": out.stats.scans, "points": out.stats.points, "rows": table.height}
    if update:
        doc = golden_document(
            table,
            cfg,
            n_scans=out.stats.scans,
            n_points=out.stats.points,
            drive=drive_info,
            identity=identity,
        )
        write_text(gpath, json.dumps(doc, indent=1, sort_keys=False) + "\n")  # complete or untouched
        return CheckResult([], table.height, True, damaged=out.stats.damaged)
    assert golden is not None
    return CheckResult(
        compare(golden, table, totals),
        table.height,
        False,
        drive_note=_drive_note(golden, identity),
        damaged=out.stats.damaged,
    )


def check_results(results: str | Path, golden_path: str | Path) -> CheckResult:
    """Compare a results file written earlier (``replay --results``) with a golden file, no replay.

    The file's metadata names its settings and drive; settings that differ from the golden
    file's are reported first. Totals (scans, points) are not in a results file; rows are.
    """
    golden = load_golden(golden_path)
    table, record = read_results(results)
    if record is None:
        raise GoldenFileError(
            f"{results}: carries no {METADATA_KEY!r} metadata (settings unknown): write it with this "
            "version's replay --results"
        )
    differ = settings_difference(golden["replay"], record.get("replay", {}))
    note = _drive_note(golden, record.get("drive"))
    if differ:
        return CheckResult([], table.height, False, tuple(differ), note)
    return CheckResult(compare(golden, table, {"rows": table.height}), table.height, False, (), note)


def _config(stored: dict[str, Any], workers: int) -> ReplayConfig:
    try:
        return config_from_json(stored, workers=workers)
    except SettingsError as exc:
        raise GoldenFileError(f"golden file replay settings: {exc}") from None


__all__ = [
    "CheckResult",
    "Drift",
    "GoldenFileError",
    "check_drive",
    "check_results",
    "compare",
    "config_from_json",
    "config_to_json",
    "drift_report",
    "golden_document",
    "load_golden",
]
