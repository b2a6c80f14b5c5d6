"""Every Rerun entity path and timeline the replay logs to, in one place.

The review layout (:mod:`blueprints.review`) and the replay's logging (``replay.rerun_log``) both
build their paths from these names, so the layout cannot drift from the data.

Entity tree of a replay recording (``{tree}`` = ``tree_007``, ``{d}`` = ``d2440`` i.e. the
sensor-to-nozzle distance in millimetres, ``{model}`` = ``paper`` | ``so3`` | ``rigid``)::

    /                                        ViewCoordinates RIGHT_HAND_Z_UP (static)
    /world                                   local ENU tangent plane (canopycorr.frames "world")
    /world/vehicle                           Transform3D world_T_base_link per INS sample; axes (static)
    /world/vehicle/lidar                     Transform3D base_link_T_velodyne, the mount (static)
    /world/vehicle/lidar/scan                Points3D, one raw rotation per scan, velodyne frame
    /world/track                             LineStrips3D, the INS track (static, logged at the end)
    /world/trees/{tree}                      Transform3D world_T_base_link at the tree's reference time
    /world/trees/{tree}/scanned              Points3D, canopy points in base_link at sensing
    /world/trees/{tree}/{model}/{d}          Points3D, the model's prediction in the nozzle frame
    /tree/{d}/density_before/{model}         DepthImage, colour-mapped counts (x right, z up) before
    /tree/{d}/density_after/{model}          DepthImage, counts after correction, same grid
    /tree/{d}/boundary/{model}               LineStrips2D, scanned (green) and corrected (orange) hulls
    /series/attitude/{roll,pitch,yaw}        Scalars, INS attitude in degrees
    /series/offtarget/{model}/{d}            Scalars, off-target % per tree at its reference time
    /series/error/{model}/{d}                Scalars, error against the truth (simulated drives)
    /results                                 TextDocument (markdown): the results table (static)

Timelines: ``clock`` (timestamp, the drive's shared host clock, ns-exact), ``scan`` (sequence,
rotation index) and ``row_distance_mm`` (sequence, integer millimetres travelled along the INS
track). Distance is a sequence rather than a duration: a duration timeline would be displayed in
seconds, and integer millimetres keep it exact and sortable.
"""

from __future__ import annotations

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
TREE_2D = "/tree"
SERIES = "/series"
ATTITUDE = "/series/attitude"
OFFTARGET = "/series/offtarget"
ERROR = "/series/error"
RESULTS = "/results"

ATTITUDE_AXES = ("roll", "pitch", "yaw")


def distance_key(distance_m: float) -> str:
    """Path segment for a sensor-to-nozzle distance: 2.44 -> ``d2440`` (millimetres, exact)."""
    return f"d{round(distance_m * 1000):04d}"


def tree_key(tree_id: int) -> str:
    """Path segment for a tree: 7 -> ``tree_007``."""
    return f"tree_{tree_id:03d}"


def tree_root(tree_id: int) -> str:
    return f"{TREES}/{tree_key(tree_id)}"


def tree_scanned(tree_id: int) -> str:
    return f"{tree_root(tree_id)}/scanned"


def tree_corrected(tree_id: int, model: str, distance_m: float) -> str:
    return f"{tree_root(tree_id)}/{model}/{distance_key(distance_m)}"


def density_before(model: str, distance_m: float) -> str:
    return f"{TREE_2D}/{distance_key(distance_m)}/density_before/{model}"


def density_after(model: str, distance_m: float) -> str:
    return f"{TREE_2D}/{distance_key(distance_m)}/density_after/{model}"


def boundary(model: str, distance_m: float) -> str:
    return f"{TREE_2D}/{distance_key(distance_m)}/boundary/{model}"


def attitude_series(axis: str) -> str:
    if axis not in ATTITUDE_AXES:
        raise ValueError(f"attitude axis must be one of {ATTITUDE_AXES}, got {axis!r}")
    return f"{ATTITUDE}/{axis}"


def offtarget_series(model: str, distance_m: float) -> str:
    return f"{OFFTARGET}/{model}/{distance_key(distance_m)}"


def error_series(model: str, distance_m: float) -> str:
    return f"{ERROR}/{model}/{distance_key(distance_m)}"
