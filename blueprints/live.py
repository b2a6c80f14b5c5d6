"""The live layout of a recording: the latest scan, the track on a map and top-down, the sensors'
health as time series, and the warnings.

The map needs tiles from the network; in the field there is none, so the local top-down view
(metres from the track's start) shows the same track without it.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from blueprints import paths

#: The time series show the last minute behind the time cursor.
SERIES_WINDOW_S = 60.0


def _series(name: str, group: str) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(
        name=name,
        origin=f"{paths.LIVE_SERIES}/{group}",
        contents="$origin/**",
        time_ranges=[
            rrb.VisibleTimeRange(
                paths.TIMELINE_CLOCK,
                start=rrb.TimeRangeBoundary.cursor_relative(seconds=-SERIES_WINDOW_S),
                end=rrb.TimeRangeBoundary.cursor_relative(seconds=0),
            )
        ],
    )


def build_live_blueprint() -> rrb.Blueprint:
    """The one definition of the live layout."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="Latest scan", origin="/live/lidar", contents="$origin/**"),
                rrb.TextLogView(name="Warnings", origin=paths.LIVE_WARNINGS),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.MapView(name="Map", origin=paths.LIVE_MAP, contents="$origin/**"),
                rrb.Spatial2DView(name="Track (local, m)", origin=paths.LIVE_LOCAL, contents="$origin/**"),
            ),
            rrb.Vertical(
                _series("Packet rates (1/s)", "rate"),
                _series("Dropped", "dropped"),
                _series("Malformed", "malformed"),
                _series("Clock offsets (s)", "offset"),
                _series("GNSS, PPS, speed", "gnss"),
                _series("Disk", "disk"),
            ),
            column_shares=[3, 2, 2],
        ),
        collapse_panels=False,
    )
