"""INS solutions from a CSV file (one row per solution), for pcap imports that lack an INS stream.

Columns (header row required, names exact, any order; extra columns are ignored):

==========================  ========  ====================================================
column                      required  meaning
==========================  ========  ====================================================
``time_utc_s``              yes*      device time, UTC epoch seconds (float)
``time_utc_ns``             yes*      device time, UTC epoch nanoseconds (int); either one
``receive_time_utc_s``      no        host receive time (s); default: the device time
``roll_deg``                yes       positive right side down
``pitch_deg``               yes       positive nose up
``yaw_deg``                 yes       heading clockwise from true north, 0..360
``latitude_deg``            yes       WGS-84
``longitude_deg``           yes       WGS-84
``altitude_m``              yes       ellipsoidal height
``velocity_east_mps``       no        also ``velocity_north_mps``, ``velocity_up_mps``
``roll_std_deg``            no        also ``pitch_std_deg``, ``yaw_std_deg``
``position_std_east_m``     no        also ``position_std_north_m``, ``position_std_up_m``
``status``                  no        device status code (int)
``gps_ms_of_week``          no        GPS milliseconds of week as sent (int)
==========================  ========  ====================================================

Empty optional cells are NaN (or -1 / 0 for the integer columns).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

from recorder.errors import RecorderError
from recorder.records import InsSolution

REQUIRED = ("roll_deg", "pitch_deg", "yaw_deg", "latitude_deg", "longitude_deg", "altitude_m")
TIME_COLUMNS = ("time_utc_ns", "time_utc_s")


class InsCsvError(RecorderError):
    """A CSV that cannot be read as INS solutions (names file, line and column)."""


@dataclass(frozen=True)
class InsCsvRow:
    """One CSV row: the host receive time (ns) and the solution."""

    receive_ns: int
    solution: InsSolution


def _float(row: dict[str, str], col: str, where: str, *, required: bool) -> float:
    raw = (row.get(col) or "").strip()
    if not raw:
        if required:
            raise InsCsvError(f"{where}: column {col!r} is empty")
        return math.nan
    try:
        return float(raw)
    except ValueError:
        raise InsCsvError(f"{where}: column {col!r} holds {raw!r}, not a number") from None


#: What the log format's integer fields hold (docs/log-format.md): GPS milliseconds of a week
#: (-1: not sent), the device status code (int32), device time in ns (int64).
_INT_RANGES = {
    "gps_ms_of_week": (-1, 7 * 86_400_000 - 1),
    "status": (-(2**31), 2**31 - 1),
    "time_utc_ns": (-(2**63), 2**63 - 1),
}


def _int(row: dict[str, str], col: str, where: str, default: int) -> int:
    raw = (row.get(col) or "").strip()
    if not raw:
        return default
    try:
        value = int(raw)
    except ValueError:
        raise InsCsvError(f"{where}: column {col!r} holds {raw!r}, not an integer") from None
    lo, hi = _INT_RANGES[col]
    if not lo <= value <= hi:
        raise InsCsvError(f"{where}: column {col!r} holds {value}, outside [{lo}, {hi}]")
    return value


_RANGES = {
    "pitch_deg": (-90.0, 90.0),
    "latitude_deg": (-90.0, 90.0),
    "longitude_deg": (-180.0, 180.0),
}
_MAX_TIME_NS = 2**31 * 1_000_000_000  # builtin_interfaces/Time holds int32 seconds


def _check_row(t_ns: int, receive_s: float, values: dict[str, float], where: str) -> None:
    """Refuse values no INS reports (naming the column), rather than writing a wrong drive."""
    if not 0 <= t_ns < _MAX_TIME_NS:
        raise InsCsvError(f"{where}: device time {t_ns} ns is outside 1970..2038 (UTC epoch)")
    if not math.isnan(receive_s) and not 0 <= receive_s * 1e9 < _MAX_TIME_NS:
        raise InsCsvError(f"{where}: column 'receive_time_utc_s' holds {receive_s}, outside 1970..2038")
    for col, value in values.items():
        if not math.isfinite(value):
            raise InsCsvError(f"{where}: column {col!r} holds {value}, not a finite number")
        lo, hi = _RANGES.get(col, (-math.inf, math.inf))
        if not lo <= value <= hi:
            raise InsCsvError(f"{where}: column {col!r} holds {value}, outside [{lo}, {hi}]")


def read_ins_csv(path: str | Path) -> list[InsCsvRow]:
    """All rows of an INS CSV, sorted by receive time; :class:`InsCsvError` names what is wrong."""
    path = Path(path)
    try:
        return _read_rows(path)
    except OSError as e:
        raise InsCsvError(f"{path}: cannot read ({e.strerror or e})") from None
    except UnicodeDecodeError as e:
        raise InsCsvError(f"{path}: not a UTF-8 text CSV (byte offset {e.start}: {e.reason})") from None
    except csv.Error as e:
        raise InsCsvError(f"{path}: not a readable CSV ({e})") from None


def _read_rows(path: Path) -> list[InsCsvRow]:
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        cols = set(reader.fieldnames or [])
        missing = [c for c in REQUIRED if c not in cols]
        if not cols & set(TIME_COLUMNS):
            missing.insert(0, "time_utc_s or time_utc_ns")
        if missing:
            raise InsCsvError(f"{path}: line 1: missing column(s) {', '.join(missing)}")
        rows = []
        for line_no, row in enumerate(reader, start=2):
            where = f"{path}: line {line_no}"
            if "time_utc_ns" in cols and (row.get("time_utc_ns") or "").strip():
                t_ns = _int(row, "time_utc_ns", where, 0)
            else:
                t_s = _float(row, "time_utc_s", where, required=True)
                if not math.isfinite(t_s):
                    raise InsCsvError(f"{where}: column 'time_utc_s' holds {t_s}, not a finite number")
                t_ns = round(t_s * 1e9)
            rx = _float(row, "receive_time_utc_s", where, required=False)
            v = [_float(row, c, where, required=True) for c in REQUIRED]
            _check_row(t_ns, rx, dict(zip(REQUIRED, v, strict=True)), where)
            sol = InsSolution(
                device_time_ns=t_ns,
                roll_deg=v[0],
                pitch_deg=v[1],
                yaw_deg=v[2],
                latitude_deg=v[3],
                longitude_deg=v[4],
                altitude_m=v[5],
                velocity_enu_mps=(
                    _float(row, "velocity_east_mps", where, required=False),
                    _float(row, "velocity_north_mps", where, required=False),
                    _float(row, "velocity_up_mps", where, required=False),
                ),
                gps_ms_of_week=_int(row, "gps_ms_of_week", where, -1),
                status=_int(row, "status", where, 0),
                roll_std_deg=_float(row, "roll_std_deg", where, required=False),
                pitch_std_deg=_float(row, "pitch_std_deg", where, required=False),
                yaw_std_deg=_float(row, "yaw_std_deg", where, required=False),
                position_std_m=(
                    _float(row, "position_std_east_m", where, required=False),
                    _float(row, "position_std_north_m", where, required=False),
                    _float(row, "position_std_up_m", where, required=False),
                ),
            )
            rows.append(InsCsvRow(t_ns if math.isnan(rx) else round(rx * 1e9), sol))
    rows.sort(key=lambda r: r.receive_ns)
    return rows
