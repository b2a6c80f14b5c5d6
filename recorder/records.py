"""Immutable records that flow from the sensor parsers into the log and out of it again."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class InsSolution:
    """One decoded INS-GNSS navigation solution.

    Attitude follows :mod:`canopycorr.frames`: ``yaw_deg`` is the heading clockwise from true
    north (0..360), ``pitch_deg`` positive nose up, ``roll_deg`` positive right side down.
    ``device_time_ns`` is the device's own time mapped to UTC nanoseconds (GPS time minus leap
    seconds); ``gps_ms_of_week`` is what the device sent, when it sent one. Standard deviations are
    NaN where the device does not give them.
    """

    device_time_ns: int
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    velocity_enu_mps: tuple[float, float, float] = (float("nan"), float("nan"), float("nan"))
    gps_ms_of_week: int = -1
    status: int = 0
    roll_std_deg: float = float("nan")
    pitch_std_deg: float = float("nan")
    yaw_std_deg: float = float("nan")
    position_std_m: tuple[float, float, float] = (float("nan"), float("nan"), float("nan"))
