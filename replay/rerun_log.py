"""Everything the replay logs to Rerun, under the entity paths of :mod:`blueprints.paths`.

One ``RecordingStream`` with the fixed application id (the viewer matches blueprints by it).
The raw scans go one ``log`` call per scan (thinned by default: :mod:`replay.raw_mode`); poses and
scalars are buffered and sent with ``send_columns`` in blocks, about 250x cheaper per row, and each
tree's clouds, density maps and outlines every :data:`TREE_BLOCK` trees. Times are ns-exact
``datetime64``.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import sysconfig
import uuid
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from blueprints import paths
from blueprints.review import build_blueprint
from canopycorr.correction import MODEL_NAMES
from canopycorr.pipeline import TreeResult
from canopycorr.timeline import InsTimeline
from recorder.atomic import write_back
from recorder.stopping import STOP
from replay.drive_info import DriveFacts
from replay.engine import ReplayConfig, TreeOutcome
from replay.errors import ReplayError
from replay.lidar import Scan
from replay.raw_mode import DEFAULT_RAW, raw_rule, raw_steps
from replay.rerun_review import log_review
from replay.rerun_style import (
    CORRECTED_COLORS,
    INTENSITY_LUT,
    SCANNED_COLOR,
    TRACK_COLOR,
    TRUE_COLOR,
    density_points,
    legend_markdown,
    log_density_guides,
    series_color,
)

_NS = 1_000_000_000
COLUMN_BLOCK = 4096
#: Trees whose density maps and boundaries are buffered before one send_columns per entity.
TREE_BLOCK = 32
RAW_RADIUS = 0.02
#: Raw scans without intensity (a scan built without it) in a neutral grey.
RAW_COLOR = (150, 150, 150)
TREE_RADIUS = 0.025
#: Density cells drawn as points of half the smaller cell side (0.15 x 0.19 m cells).
DENSITY_RADIUS = 0.075
#: Tree ids go to the viewer as class ids, which are 16-bit.
MAX_TREE_ID = 65535
#: Raw points logged between two waits for the sink (about 5 s of a VLP-16 at 300k points/s).
FLUSH_POINTS = 1_500_000


_RingsRow = tuple[float, float, list[NDArray[np.float64]]]  # clock time, row position, outlines
#: A tree's cloud: clock time, row position, points in world coordinates, their tree's class ids.
_CloudRow = tuple[float, float, NDArray[np.float32], NDArray[np.uint16]]
#: A density map as points: clock time, row position, cell centres (x, -z), their colours.
_DensityRow = tuple[float, float, NDArray[np.float32], NDArray[np.uint8]]


class ViewerError(ReplayError):
    """No Rerun viewer to spawn, or it would not start (a ValueError: the CLI prints one line)."""


class RecordingWriteError(ReplayError):
    """The SDK could not write the recording (e.g. a full disk); the message is its one-line reason."""


def flush(rec: rr.RecordingStream) -> None:
    """Wait for the sink; its failure (the file writer gave up) as one :class:`RecordingWriteError`."""
    try:
        rec.flush()
    except RuntimeError as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RecordingWriteError(reason) from None


def viewer_executable() -> Path:
    """The ``rerun`` viewer to spawn: the one installed beside this interpreter (the environment's
    scripts folder, found whether or not the environment is activated), else the first on PATH."""
    name = "rerun.exe" if os.name == "nt" else "rerun"
    beside = Path(sysconfig.get_path("scripts")) / name
    if beside.is_file() and os.access(beside, os.X_OK):
        return beside
    found = shutil.which("rerun")
    if found is None:
        raise ViewerError(
            f"no Rerun viewer to spawn: none at {beside} nor on PATH "
            "(install rerun-sdk==0.41.0 in this environment, or write an .rrd with --rrd)"
        )
    return Path(found)


def new_recording(app_id: str, *, recording_id: str | None = None) -> rr.RecordingStream:
    """The SDK's recording stream, made whole before a stop signal is raised: a stop landing
    inside its constructor left a half-made stream, whose finaliser then printed a traceback
    (``'RecordingStream' object has no attribute 'inner'``) after the stop's own line."""
    with STOP.shielded("the recording"):
        return rr.RecordingStream(app_id, recording_id=recording_id)


def open_recording(
    *,
    rrd: str | Path | None = None,
    spawn: bool = False,
    connect: str | None = None,
    distances_m: Sequence[float] = (2.44, 4.88, 7.32),
    recording_id: str | None = None,
    models: Sequence[str] = MODEL_NAMES,
    prescriptions: bool = False,
) -> rr.RecordingStream:
    """A recording stream with the review blueprint as default (with the spray maps when the
    replay computes ``prescriptions``), to a file, a spawned or a remote viewer."""
    rec = new_recording(paths.APP_ID, recording_id=recording_id or str(uuid.uuid4()))
    layout = build_blueprint(tuple(distances_m), tuple(models), prescriptions=prescriptions)
    attach_sink(rec, layout, rrd=rrd, spawn=spawn, connect=connect)
    return rec


def attach_sink(
    rec: rr.RecordingStream,
    blueprint: rrb.Blueprint,
    *,
    rrd: str | Path | None = None,
    spawn: bool = False,
    connect: str | None = None,
) -> bool:
    """Send ``rec`` to a file, a spawned viewer or a remote one, with ``blueprint`` as its default
    layout; False when no sink was asked for. A viewer that will not start is one line."""
    if rrd is not None:
        Path(rrd).parent.mkdir(parents=True, exist_ok=True)
        rec.save(str(rrd), default_blueprint=blueprint)
    elif spawn:
        viewer = viewer_executable()
        try:
            rr.spawn(executable_path=str(viewer), recording=rec, default_blueprint=blueprint)
        except RuntimeError as exc:  # the viewer would not start: one line, not the SDK's trace
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ViewerError(f"the Rerun viewer {viewer} did not start: {reason}") from None
    elif connect is not None:
        rec.connect_grpc(connect, default_blueprint=blueprint)
    else:
        return False
    return True


def _datetimes(t_s: NDArray[np.float64]) -> NDArray[np.datetime64]:
    return np.round(np.asarray(t_s, dtype=np.float64) * _NS).astype(np.int64).astype("datetime64[ns]")


def tree_class_ids(tree_id: int, n_points: int) -> NDArray[np.uint16]:
    """The tree id once per point, as Rerun class ids (16-bit, so tree ids up to 65535)."""
    if not 0 <= tree_id <= MAX_TREE_ID:
        raise ValueError(f"tree id {tree_id} does not fit a Rerun class id (0..{MAX_TREE_ID})")
    return np.full(n_points, tree_id, dtype=np.uint16)


class RerunLogger:
    """The replay sink that writes every stage to one Rerun recording."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        on_end: Callable[[rr.RecordingStream, list[TreeOutcome]], None] | None = None,
        *,
        raw: str = DEFAULT_RAW,
        file: Path | None = None,
    ) -> None:
        self.rec = rec
        self.raw = raw
        # The .rrd the recording is written to, if any: sent on to disk at each flush and as the
        # recording ends, so that its commit does not wait for all of it (recorder.atomic.write_back).
        self._file = file
        self._scan_step, self._point_step = raw_steps(raw)  # 0: no raw scans
        self._n_scans = 0
        self._n_decoded_points = 0
        self._on_end = on_end  # e.g. recording properties from the drive's headline numbers
        self._series: dict[str, list[tuple[float, float]]] = defaultdict(list)
        self._n_raw_points = 0
        self._since_flush = 0
        # Per tree and distance: density maps and boundaries, sent in columns every TREE_BLOCK trees.
        self._density: dict[str, list[_DensityRow]] = defaultdict(list)
        self._models: tuple[str, ...] = ()
        self._simulated = False
        self._origin: object | None = None
        self._track: NDArray[np.float64] | None = None
        # Outlines per (model, distance): one entity each, its corrected outline in the model's colour.
        self._rings: dict[tuple[str, float], list[tuple[float, float, list[NDArray[np.float64]]]]] = (
            defaultdict(list)
        )
        # Per cloud entity (scanned, corrected per model and distance, true): its colour and rows.
        self._clouds: dict[str, tuple[tuple[int, int, int], list[_CloudRow]]] = {}
        self._trees_buffered = 0

    # -------------------------------------------------------------------------------- lifecycle
    def begin(self, info: DriveFacts, timeline: InsTimeline | None, config: ReplayConfig) -> None:
        rec = self.rec
        rec.log(paths.ROOT, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        mount = info.mount
        rec.log(
            paths.LIDAR,
            rr.Transform3D(translation=mount.translation, mat3x3=mount.rotation),
            static=True,
        )
        rec.log(paths.VEHICLE, rr.TransformAxes3D(axis_length=1.0), static=True)
        # The raw scans' size once, static: each rotation then carries its points and colours
        # (static colours would shadow every scan's own).
        rec.log(paths.LIDAR_SCAN, rr.Points3D.from_fields(radii=RAW_RADIUS), static=True)
        self._send_raw_property()
        self._models = tuple(config.models)
        self._simulated = bool(info.metadata.get("canopycorr.simulation"))
        rec.log(
            paths.LEGEND,
            rr.TextDocument(
                legend_markdown(config.models, self._simulated), media_type=rr.MediaType.MARKDOWN
            ),
            static=True,
        )
        log_density_guides(rec)
        for axis, color in zip(
            paths.ATTITUDE_AXES, ((220, 40, 40), (40, 160, 40), (40, 40, 220)), strict=True
        ):
            rec.log(paths.attitude_series(axis), rr.SeriesLines(colors=[color], names=[axis]), static=True)
        # Per-tree series in their model's colour, darker with distance (no correction in grey).
        n = len(config.distances_m)
        # Points, never lines: a line would join neighbouring trees, which share nothing.
        for k, d in enumerate(config.distances_m):
            for model in (*config.models, "none"):
                style = rr.SeriesPoints(
                    colors=[series_color(model, k, n)], names=[f"{model} {d:.2f} m"], marker_sizes=[3.0]
                )
                rec.log(paths.offtarget_series(model, d), style, static=True)
                rec.log(paths.error_series(model, d), style, static=True)
        if timeline is None:
            return
        self._origin = timeline.origin
        self._track = timeline.position_enu
        t = timeline.t_s
        quat = Rotation.from_matrix(timeline.rotation_at(t)).as_quat()
        dist_mm = np.round(timeline.distance_m * 1000).astype(np.int64)
        attitude = {"roll": timeline.roll_deg, "pitch": timeline.pitch_deg, "yaw": timeline.yaw_deg}
        for lo in range(0, t.size, COLUMN_BLOCK):
            sl = slice(lo, lo + COLUMN_BLOCK)
            idx = [
                rr.TimeColumn(paths.TIMELINE_CLOCK, timestamp=_datetimes(t[sl])),
                rr.TimeColumn(paths.TIMELINE_ROW_DISTANCE, sequence=dist_mm[sl]),
            ]
            rec.send_columns(
                paths.VEHICLE,
                indexes=idx,
                columns=rr.Transform3D.columns(translation=timeline.position_enu[sl], quaternion=quat[sl]),
            )
            for axis, values in attitude.items():
                rec.send_columns(
                    paths.attitude_series(axis), indexes=idx, columns=rr.Scalars.columns(scalars=values[sl])
                )
        step = max(1, t.size // 5000)
        rec.log(
            paths.TRACK,
            rr.LineStrips3D([timeline.position_enu[::step]], colors=[TRACK_COLOR], radii=[0.03]),
            static=True,
        )

    def _set_time(self, t_s: float, distance_m: float, scan_index: int | None = None) -> None:
        """Set the clock (and scan, distance) for the next logs; other timelines are cleared."""
        rec = self.rec
        rec.reset_time()
        rec.set_time(paths.TIMELINE_CLOCK, timestamp=np.datetime64(round(t_s * _NS), "ns"))
        if scan_index is not None:
            rec.set_time(paths.TIMELINE_SCAN, sequence=scan_index)
        if math.isfinite(distance_m):
            rec.set_time(paths.TIMELINE_ROW_DISTANCE, sequence=round(distance_m * 1000))

    def _send_raw_property(self, *, final: bool = False) -> None:
        """The raw mode and its rule as the recording property ``raw_scans`` (at the end with the
        points decoded and logged)."""
        fields: dict[str, Any] = {"mode": self.raw, "rule": raw_rule(self.raw)}
        if final:
            fields |= {"points_decoded": self._n_decoded_points, "points_logged": self._n_raw_points}
        self.rec.send_property("raw_scans", rr.AnyValues(**fields))

    def scan(self, scan: Scan, distance_m: float) -> None:
        self._n_decoded_points += scan.points.shape[0]
        self._n_scans += 1
        if self._scan_step == 0 or (self._n_scans - 1) % self._scan_step:
            return
        step = self._point_step
        self._set_time(scan.t_s, distance_m, scan.index)
        points, intensity = scan.points, scan.intensity
        if intensity is not None and intensity.shape[0] == points.shape[0]:
            colors = INTENSITY_LUT[intensity[::step]]
            points = points[::step]
            self.rec.log(paths.LIDAR_SCAN, rr.Points3D(points, colors=colors))
        else:
            points = points[::step]
            self.rec.log(paths.LIDAR_SCAN, rr.Points3D(points, colors=[RAW_COLOR]))
        self._n_raw_points += points.shape[0]
        self._since_flush += points.shape[0]
        if self._since_flush >= FLUSH_POINTS:
            # Wait for the sink now and then: logging is asynchronous, and a sink slower than the
            # replay would otherwise queue the backlog in memory, growing with the drive.
            flush(self.rec)
            self._since_flush = 0
            self._write_back()

    def tree(self, row_position_m: float, outcomes: list[TreeOutcome], timeline: InsTimeline) -> None:
        if not outcomes:
            return
        results = [o.result for o in outcomes if isinstance(o.result, TreeResult)]
        if len(results) != len(outcomes):
            raise TypeError("RerunLogger.tree needs the full tree results (with points)")
        first = results[0]
        world_T_body = timeline.pose_at(first.t_ref_s).world_T_body
        ids = tree_class_ids(first.tree_id, first.scanned_points.shape[0])
        # One fixed entity per cloud kind, one row per tree, points in world coordinates: the
        # number of entity paths (each costs the SDK memory for the whole recording) stays flat.
        # Buffered like the maps and outlines: one send_columns per entity every TREE_BLOCK trees
        # costs about half the CPU of seven rr.log calls a tree.
        when = (first.t_ref_s, row_position_m)
        # The map before correction is one per tree (every result shares it): drawn once.
        before = density_points(first.density_before)
        self._cloud(paths.TREES_SCANNED, SCANNED_COLOR, when, world_T_body.apply(first.scanned_points), ids)
        for o, r in zip(outcomes, results, strict=True):
            # A prediction holds the scan's points, moved: the same class ids.
            corrected = world_T_body.apply(r.corrected_points)
            self._cloud(
                paths.tree_corrected(r.model, r.distance_m), CORRECTED_COLORS[r.model], when, corrected, ids
            )
            if r.model == first.model:  # before correction: the same for every model
                drawn = (
                    before if r.density_before is first.density_before else density_points(r.density_before)
                )
                self._density[paths.density_before(r.distance_m)].append((*when, *drawn))
                if o.true_points is not None:
                    self._cloud(
                        paths.tree_true(r.distance_m),
                        TRUE_COLOR,
                        when,
                        world_T_body.apply(o.true_points),
                        ids,
                    )
            self._density[paths.density_after(r.model, r.distance_m)].append(
                (*when, *density_points(r.density_after))
            )
            # 2D views have y down: draw x-z with z up by negating z; close every ring.
            outlines = [r.polygon_scanned, r.polygon_corrected]
            if o.true_points is not None and o.true_outline is not None:
                outlines.append(o.true_outline)
            rings = [np.vstack([p, p[:1]]) * [1.0, -1.0] for p in outlines if len(p)]
            self._rings[r.model, r.distance_m].append((*when, rings))
            off = r.offtarget_pct if o.offtarget_residual_pct is None else o.offtarget_residual_pct
            self._series[paths.offtarget_series(r.model, r.distance_m)].append((r.t_ref_s, off))
            if o.offtarget_uncorrected_pct is not None:
                self._series[paths.offtarget_series("none", r.distance_m)].append(
                    (r.t_ref_s, o.offtarget_uncorrected_pct)
                )
            if o.error_corrected_m is not None and o.error_uncorrected_m is not None:
                self._series[paths.error_series(r.model, r.distance_m)].append(
                    (r.t_ref_s, o.error_corrected_m)
                )
                self._series[paths.error_series("none", r.distance_m)].append(
                    (r.t_ref_s, o.error_uncorrected_m)
                )

        self._trees_buffered += 1
        if self._trees_buffered >= TREE_BLOCK:
            self._send_tree_columns()

    def _cloud(
        self,
        path: str,
        color: tuple[int, int, int],
        when: tuple[float, float],
        points: NDArray[np.float64],
        ids: NDArray[np.uint16],
    ) -> None:
        """Buffer one tree's cloud for ``path`` (sent by :meth:`_send_tree_columns`)."""
        self._clouds.setdefault(path, (color, []))[1].append((*when, points.astype(np.float32), ids))

    def _send_tree_columns(self) -> None:
        """The buffered clouds, density images and boundaries, one ``send_columns`` per entity."""
        rec = self.rec
        for path, (color, crows) in self._clouds.items():
            if not crows:
                continue
            t, dist, pts, cids = zip(*crows, strict=True)
            rec.send_columns(
                path,
                indexes=self._tree_index(t, dist),
                columns=[
                    *rr.Points3D.columns(
                        positions=np.concatenate(pts), class_ids=np.concatenate(cids)
                    ).partition([len(p) for p in pts]),
                    *rr.Points3D.columns(colors=[color] * len(pts), radii=[TREE_RADIUS] * len(pts)),
                ],
            )
            crows.clear()
        for path, drows in self._density.items():
            if not drows:
                continue
            t, dist, xy, colors = zip(*drows, strict=True)
            lengths = [len(p) for p in xy]
            rec.send_columns(
                path,
                indexes=self._tree_index(t, dist),
                columns=[
                    *rr.Points2D.columns(
                        positions=np.concatenate(xy), colors=np.concatenate(colors)
                    ).partition(lengths),
                    *rr.Points2D.columns(radii=[DENSITY_RADIUS] * len(xy)),
                ],
            )
            drows.clear()
        for (model, distance_m), rows in self._rings.items():
            if not rows:
                continue
            t, dist, rings = zip(*rows, strict=True)
            strips = [ring for row in rings for ring in row]
            kinds = (
                (SCANNED_COLOR, "scanned"),
                (CORRECTED_COLORS[model], f"{model} {distance_m:.2f} m"),
                (TRUE_COLOR, "true"),
            )
            strip_colors = [c for row in rings for c, _ in kinds[: len(row)]]
            labels = [name for row in rings for _, name in kinds[: len(row)]]
            lengths = [len(row) for row in rings]
            rec.send_columns(
                paths.boundary(model, distance_m),
                indexes=self._tree_index(t, dist),
                columns=[
                    *rr.LineStrips2D.columns(strips=strips, colors=strip_colors, labels=labels).partition(
                        lengths
                    ),
                    *rr.LineStrips2D.columns(radii=[0.012] * len(rings), show_labels=[True] * len(rings)),
                ],
            )
            rows.clear()
        self._trees_buffered = 0

    @staticmethod
    def _tree_index(t: Sequence[float], dist: Sequence[float]) -> list[rr.TimeColumn]:
        index = [rr.TimeColumn(paths.TIMELINE_CLOCK, timestamp=_datetimes(np.asarray(t)))]
        d = np.asarray(dist, dtype=np.float64)
        if np.isfinite(d).all():
            index.append(
                rr.TimeColumn(paths.TIMELINE_ROW_DISTANCE, sequence=np.round(d * 1000).astype(np.int64))
            )
        return index

    def end(self, outcomes: list[TreeOutcome]) -> None:
        rec = self.rec
        self._write_back()  # what is written so far, while the last views are made
        self._send_tree_columns()
        for path, rows in sorted(self._series.items()):
            uniq = dict(rows)  # the "none" series gets one value per model: keep one per time
            t = np.array(sorted(uniq), dtype=np.float64)
            v = np.array([uniq[k] for k in sorted(uniq)], dtype=np.float64)
            rec.send_columns(
                path,
                indexes=[rr.TimeColumn(paths.TIMELINE_CLOCK, timestamp=_datetimes(t))],
                columns=rr.Scalars.columns(scalars=v),
            )
        log_review(rec, outcomes, self._origin, self._models, self._track)
        self._send_raw_property(final=True)
        if self._on_end is not None:
            self._on_end(rec, outcomes)
        flush(rec)

    def _write_back(self) -> None:
        if self._file is not None:
            write_back(self._file)

    def close(self) -> None:
        """Flush and end the recording (disconnected even when the flush failed)."""
        try:
            flush(self.rec)
        finally:
            with contextlib.suppress(RuntimeError):  # the flush's error, if any, is the one to report
                self.rec.disconnect()
