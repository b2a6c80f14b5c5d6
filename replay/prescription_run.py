"""The offline prescription twin in a replay: the stage set up for a drive, its outputs after it.

:func:`prescription_stage` builds the stage for a drive (the models of the replay plus ``none``,
its distances, the drive's mount height, its truth when simulated); :func:`finish_prescriptions`
writes the prescriptions file and puts the counts and spray scores into the summary.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from canopycorr.prescription import MODEL_NONE
from replay.config import ReplayConfig
from replay.prescribe import PrescriptionConfig
from replay.prescription_out import write_prescriptions
from replay.prescription_stage import POSE_ARRIVAL, PrescriptionStage, mount_height
from replay.source import DriveSource


@dataclass(frozen=True)
class PrescriptionFiles:
    """What the prescription twin produced: rows, slices, scores, notes and the files."""

    rows: int
    slices: int
    prescriptions: int
    spray: tuple[dict[str, Any], ...]
    notes: tuple[str, ...]
    paths: tuple[Path, Path] | None

    def report(self) -> list[str]:
        where = f" -> {self.paths[0]} and {self.paths[1]}" if self.paths is not None else ""
        lines = [f"prescriptions: {self.prescriptions} for {self.slices} slices, {self.rows} rows{where}"]
        lines += [f"  prescription note: {n}" for n in self.notes]
        if self.prescriptions == 0:
            lines.append(
                "  prescription note: none made: slices need band points on the INS track "
                "(a drive without INS, or a window without the row, gives none)"
            )
        for s in self.spray:
            on_canopy, on_air = s["spray_on_canopy_pct"], s["spray_on_air_pct"]
            lines.append(
                f"{s['model']:>6} {s['distance_m']:>5.2f} m: spray on canopy {_pct(on_canopy)}, "
                f"on air {_pct(on_air)} ({s['canopy_cells']} canopy, {s['sprayed_cells']} sprayed cells)"
            )
        return lines


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f} %"


def prescription_stage(
    source: DriveSource,
    config: ReplayConfig,
    prescription: PrescriptionConfig | None,
    *,
    pose: str = POSE_ARRIVAL,
) -> PrescriptionStage:
    """The stage for this drive, scored against the truth on simulated drives.

    ``prescription`` (default: the library's settings with the replay's distances and ``none``
    plus the replay's models) takes the drive's own mount height: a fact of the drive. ``pose``:
    :data:`~replay.prescription_stage.POSES`.
    """
    if prescription is None:
        prescription = PrescriptionConfig(
            distances_m=tuple(config.distances_m), models=(MODEL_NONE, *config.models)
        )
    return PrescriptionStage(
        replace(prescription, mount_height_m=mount_height(source.info)), source.truth_window(), pose=pose
    )


def finish_prescriptions(
    stage: PrescriptionStage, summary: dict[str, Any], out: str | Path | None, record: dict[str, Any]
) -> PrescriptionFiles:
    """Write the table (when ``out`` is given) and add ``prescription`` and ``spray`` to the summary."""
    block = stage.block
    table = block.table()
    cfg = stage.config
    provenance = {
        **record,
        "prescription": {
            "slice_m": cfg.slice_m,
            "sections_m": [[s.z_min_m, s.z_max_m] for s in cfg.sections],
            "rate_table": {
                "density_pts_m2": list(cfg.table.density_pts_m2),
                "rate_pct": list(cfg.table.rate_pct),
            },
            "distances_m": list(cfg.distances_m),
            "models": list(cfg.models),
            "lead_s": cfg.lead_s,
            "mount_height_m": cfg.mount_height_m,
            "pose": stage.pose,
        },
    }
    paths = write_prescriptions(table, out, provenance) if out is not None else None
    spray = tuple(stage.scores())
    summary["prescription"] = {
        **provenance["prescription"],
        "slices": stage.slices,
        "prescriptions": len(block),
        "arrivals_outside_ins": stage.arrivals_outside,
        "notes": list(stage.notes),
    }
    if spray:
        summary["spray"] = list(spray)
    return PrescriptionFiles(table.height, stage.slices, len(block), spray, stage.notes, paths)


__all__ = ["PrescriptionFiles", "finish_prescriptions", "prescription_stage"]
