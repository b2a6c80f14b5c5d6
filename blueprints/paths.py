"""Every Rerun entity path and timeline the replay logs to, in one place.

The review layout (:mod:`blueprints.review`) and the replay's logging (``replay.rerun_log``) both
build their paths from these names, so the layout cannot drift from the data.

Entity tree of a replay recording (``{d}`` = ``d2440`` i.e. the sensor-to-nozzle distance in
millimetres, ``{model}`` = ``paper`` | ``so3`` | ``rigid``)::

    /                                        ViewCoordinates RIGHT_HAND_Z_UP (static)
    /world                                   local ENU tangent plane (canopycorr.frames "world")
    /world/vehicle                           Transform3D world_T_base_link per INS sample; axes (static)
    /world/vehicle/lidar                     Transform3D base_link_T_velodyne, the mount (static)
    /world/vehicle/lidar/scan                Points3D, one raw rotation per scan, velodyne frame
    /world/track                             LineStrips3D, the INS track (static, logged at the end)
    /world/trees/scanned                     Points3D, one row per tree: its canopy points at sensing
    /world/trees/{model}/{d}                 Points3D, one row per tree: the model's prediction
    /world/truth/{d}                         Points3D, one row per tree: the true canopy at spraying
                                             (simulated drives)
    /tree/{d}/density_before                 Points2D, one per occupied cell (x m, -z m), coloured
                                             by points per cell, before correction
    /tree/{d}/density_after/{model}          Points2D, the same after the model's correction
    /tree/{d}/boundary/{model}               LineStrips2D, labelled outlines: scanned, corrected, true
    /tree/scale                              Points2D + LineStrips2D: colour scale (points per cell)
                                             and metre axes (static)
    /series/attitude/{roll,pitch,yaw}        Scalars, INS attitude in degrees
    /series/offtarget/{model}/{d}            Scalars, off-target % per tree (against the truth: the
                                             residual; else the study's figure); none = uncorrected
    /series/error/{model}/{d}                Scalars, error against the truth (simulated drives)
    /by_distance/{offtarget,error}/{model}   BarChart, mean per sensor-to-nozzle distance (static)
    /map/track, /map/trees                   GeoLineStrings / GeoPoints: GNSS track, trees coloured
                                             by residual off-target (static)
    /top/track, /top/trees                   LineStrips2D / Points2D: the same in local ENU metres
    /legend                                  TextDocument (markdown): what every colour means
    /results                                 TextDocument (markdown): the results table (static)
    /prescription/{d}/truth                  Image, section-slices holding true canopy (simulated
                                             drives; static, only with prescriptions)
    /prescription/{d}/{model}/rate           Image, sections (rows, top section up) x slices
                                             (columns, along the row), coloured by rate_pct
    /prescription/{d}/{model}/score          Image, against the truth: sprayed canopy, missed
                                             canopy, spray on air (simulated drives)
    /prescription/{d}/labels                 Points2D, each strip's name and the row axis ticks
    /prescription/scores                     TextDocument (markdown): spray scores and colour rule

The tree entities hold one row per tree, logged at the tree's reference time, with the points
already in world coordinates: the canopy points (base_link at sensing) and the prediction (nozzle
frame at spraying) are both placed with world_T_base_link at the reference time, so prediction and
scan overlay and a visible time range shows several trees in their places along the row. Every
point carries its tree's id as ``class_ids`` (hovering a point names its tree; class ids are 16-bit,
so tree ids go up to 65535). The paths are the
same whatever the drive's length: each entity path costs the Rerun SDK memory for the whole
recording, so paths per tree would grow with the drive.

Timelines: ``clock`` (timestamp, the drive's shared host clock, ns-exact), ``scan`` (sequence,
rotation index) and ``row_distance_mm`` (sequence, integer millimetres travelled along the INS
track). Distance is a sequence rather than a duration: a duration timeline would be displayed in
seconds, and integer millimetres keep it exact and sortable.
"""

from __future__ import annotations

from collections.abc import Sequence

APP_ID = "canopycorr"

TIMELINE_CLOCK = "clock"
TIMELINE_SCAN = "scan"
TIMELINE_ROW_DISTANCE = "row_distance_mm"

ROOT = "/"
WORLD = "/world"
VEHICLE = "/world/vehicle"
LIDAR = "/world/vehicle/lidar"
LIDAR_SCAN = "/world/vehicle/lidar/scan"
TRACK = "/world/track"
TREES = "/world/trees"
TREES_SCANNED = "/world/trees/scanned"
TREE_2D = "/tree"
SERIES = "/series"
ATTITUDE = "/series/attitude"
OFFTARGET = "/series/offtarget"
ERROR = "/series/error"
RESULTS = "/results"
TRUTH = "/world/truth"
DENSITY_SCALE = "/tree/scale"
BY_DISTANCE = "/by_distance"
MAP = "/map"
MAP_TRACK = "/map/track"
MAP_TREES = "/map/trees"
TOP = "/top"
TOP_TRACK = "/top/track"
TOP_TREES = "/top/trees"
LEGEND = "/legend"
PRESCRIPTION = "/prescription"
PRESCRIPTION_SCORES = "/prescription/scores"
#: The figures plotted against the sensor-to-nozzle distance.
BY_DISTANCE_FIGURES = ("offtarget", "error")

ATTITUDE_AXES = ("roll", "pitch", "yaw")


def distance_key(distance_m: float) -> str:
    """Path segment for a sensor-to-nozzle distance: 2.44 -> ``d2440`` (millimetres, exact)."""
    return f"d{round(distance_m * 1000):04d}"


def tree_corrected(model: str, distance_m: float) -> str:
    """The entity of one model's predictions at one distance, one row per tree."""
    return f"{TREES}/{model}/{distance_key(distance_m)}"


def tree_entities(models: Sequence[str], distances_m: Sequence[float]) -> list[str]:
    """Every tree point entity for these models and distances: the scan, then each prediction."""
    return [TREES_SCANNED, *(tree_corrected(m, d) for m in models for d in distances_m)]


def tree_true(distance_m: float) -> str:
    """The true canopy at spraying time for one distance, one row per tree (simulated drives)."""
    return f"{TRUTH}/{distance_key(distance_m)}"


def density_before(distance_m: float) -> str:
    """The density before correction: the same for every model, so one entity per distance."""
    return f"{TREE_2D}/{distance_key(distance_m)}/density_before"


def by_distance(figure: str, model: str) -> str:
    if figure not in BY_DISTANCE_FIGURES:
        raise ValueError(f"figure must be one of {BY_DISTANCE_FIGURES}, got {figure!r}")
    return f"{BY_DISTANCE}/{figure}/{model}"


def density_after(model: str, distance_m: float) -> str:
    return f"{TREE_2D}/{distance_key(distance_m)}/density_after/{model}"


def boundary(model: str, distance_m: float) -> str:
    return f"{TREE_2D}/{distance_key(distance_m)}/boundary/{model}"


def prescription_map(distance_m: float) -> str:
    """The spray map of one sensor-to-nozzle distance: every model's strips under it."""
    return f"{PRESCRIPTION}/{distance_key(distance_m)}"


def prescription_truth(distance_m: float) -> str:
    return f"{prescription_map(distance_m)}/truth"


def prescription_rate(model: str, distance_m: float) -> str:
    return f"{prescription_map(distance_m)}/{model}/rate"


def prescription_score(model: str, distance_m: float) -> str:
    return f"{prescription_map(distance_m)}/{model}/score"


def prescription_labels(distance_m: float) -> str:
    return f"{prescription_map(distance_m)}/labels"


def attitude_series(axis: str) -> str:
    if axis not in ATTITUDE_AXES:
        raise ValueError(f"attitude axis must be one of {ATTITUDE_AXES}, got {axis!r}")
    return f"{ATTITUDE}/{axis}"


def offtarget_series(model: str, distance_m: float) -> str:
    return f"{OFFTARGET}/{model}/{distance_key(distance_m)}"


def error_series(model: str, distance_m: float) -> str:
    return f"{ERROR}/{model}/{distance_key(distance_m)}"


# --- the live view of a recording (``canopycorr record --spawn | --connect | --view-rrd``) --------
#: Entity tree of a live recording, all on the ``clock`` timeline (host receive time)::
#:
#:     /live/lidar/scan             Points3D, the latest rotation, thinned for the viewer, velodyne frame
#:     /live/map/position           GeoPoints, the INS position (MapView)
#:     /live/map/track              GeoLineStrings, the INS track so far (thinned)
#:     /live/local/track            LineStrips2D, the track top-down in metres east/north of its start
#:     /live/local/vehicle          Arrows2D, the vehicle's position and heading, top-down
#:     /live/series/{name}          Scalars: rates, drops, malformed, clock offsets, lock, fix, disk
#:     /live/warnings               TextLog, each warning as it starts (and when it clears)
LIVE_APP_ID = "canopycorr_live"
LIVE = "/live"
LIVE_SCAN = "/live/lidar/scan"
LIVE_MAP = "/live/map"
LIVE_MAP_POSITION = "/live/map/position"
LIVE_MAP_TRACK = "/live/map/track"
LIVE_LOCAL = "/live/local"
LIVE_LOCAL_TRACK = "/live/local/track"
LIVE_LOCAL_VEHICLE = "/live/local/vehicle"
LIVE_SERIES = "/live/series"
LIVE_WARNINGS = "/live/warnings"
LIVE_SERIES_GROUPS = ("rate", "dropped", "malformed", "offset", "gnss", "disk")


def live_series(group: str, name: str) -> str:
    """A live time series, e.g. ``live_series("rate", "lidar")`` -> ``/live/series/rate/lidar``."""
    if group not in LIVE_SERIES_GROUPS:
        raise ValueError(f"live series group must be one of {LIVE_SERIES_GROUPS}, got {group!r}")
    return f"{LIVE_SERIES}/{group}/{name}"
