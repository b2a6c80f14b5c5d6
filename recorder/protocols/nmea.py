"""NMEA 0183 for attitude INS output: checksum, ``$PASHR``/``$GPGGA``/``$GPRMC``/``$GPHDT``, parser.

Every sentence is ``$<talker><type>,f1,...*hh\\r\\n``; ``hh`` is the XOR of the characters between
``$`` and ``*`` as two upper-case hex digits. ``$PASHR`` carries attitude
(``hhmmss.sss,heading,T,roll,pitch,heave,roll_acc,pitch_acc,heading_acc,aiding,imu_status``, roll
positive right side down, pitch positive nose up, heading true, accuracies 1-sigma degrees);
``$GPGGA`` position (altitude above mean sea level plus the geoid separation, so their sum is the
ellipsoidal height); ``$GPRMC`` the date, speed over ground (knots) and course.

:class:`NmeaParser` takes arbitrary byte chunks and yields one :class:`InsSolution` per epoch once
the ``$PASHR`` and ``$GPGGA`` of the same UTC time have arrived (a ``$GPRMC`` of that time, sent
before them, adds the horizontal velocity). Bad checksums, malformed and unknown sentences are
counted and skipped.
"""

from __future__ import annotations

import calendar
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass

from recorder.protocols import ProtocolError
from recorder.records import InsSolution

KNOT_MPS = 1852.0 / 3600.0
MAX_SENTENCE = 256
_DAY_NS = 86_400 * 1_000_000_000
_NAN = float("nan")


def nmea_checksum(body: str | bytes) -> int:
    """XOR of the characters between ``$`` and ``*`` (pass only that part)."""
    raw = body.encode("ascii") if isinstance(body, str) else body
    c = 0
    for b in raw:
        c ^= b
    return c


def sentence(body: str) -> bytes:
    """``body`` (without ``$``) -> the full sentence with checksum and CRLF."""
    return f"${body}*{nmea_checksum(body):02X}\r\n".encode("ascii")


def _heading(deg: float) -> str:
    """Degrees in [0, 360) to 0.01, never printing 360.00."""
    return f"{round(deg % 360.0, 2) % 360.0:.2f}"


def _hhmmss(utc_ns: int, decimals: int) -> str:
    scale = 10**decimals
    ticks = (utc_ns % _DAY_NS) * scale // 1_000_000_000
    secs, frac = divmod(ticks, scale)
    h, rem = divmod(secs, 3600)
    m, s = divmod(rem, 60)
    text = f"{h:02d}{m:02d}{s:02d}"
    return f"{text}.{frac:0{decimals}d}" if decimals else text


def _degrees_minutes(value_deg: float, deg_digits: int, hemispheres: str, decimals: int) -> str:
    """``(d)ddmm.mmm,H``: whole degrees zero-padded to ``deg_digits``, minutes to ``decimals``,
    hemisphere ``hemispheres[0]`` for >= 0 else ``hemispheres[1]``; minutes never print 60."""
    a = abs(value_deg)
    d = int(a)
    minutes = (a - d) * 60.0
    if round(minutes, decimals) >= 60.0:
        d, minutes = d + 1, 0.0
    hemi = hemispheres[0] if value_deg >= 0 else hemispheres[1]
    return f"{d:0{deg_digits}d}{minutes:0{3 + decimals}.{decimals}f},{hemi}"


def _lat(lat_deg: float, decimals: int = 7) -> str:
    return _degrees_minutes(lat_deg, 2, "NS", decimals)


def _lon(lon_deg: float, decimals: int = 7) -> str:
    return _degrees_minutes(lon_deg, 3, "EW", decimals)


def encode_pashr(
    utc_ns: int,
    heading_deg: float,
    roll_deg: float,
    pitch_deg: float,
    *,
    heave_m: float = 0.0,
    roll_std_deg: float = 0.02,
    pitch_std_deg: float = 0.02,
    heading_std_deg: float = 0.05,
    aiding: int = 2,
    imu_status: int = 0,
) -> bytes:
    """``$PASHR`` attitude sentence, angles to 0.01 degree, time to the millisecond."""
    body = (
        f"PASHR,{_hhmmss(utc_ns, 3)},{_heading(heading_deg)},T,{roll_deg:+.2f},{pitch_deg:+.2f},"
        f"{heave_m:+.2f},{roll_std_deg:.3f},{pitch_std_deg:.3f},{heading_std_deg:.3f},{aiding},{imu_status}"
    )
    return sentence(body)


def encode_gpgga(
    utc_ns: int,
    lat_deg: float,
    lon_deg: float,
    altitude_m: float,
    *,
    geoid_separation_m: float = 0.0,
    quality: int = 4,
    satellites: int = 14,
    hdop: float = 0.8,
    age_s: float = 1.0,
    station: int = 0,
) -> bytes:
    """``$GPGGA`` fix; ``altitude_m`` is ellipsoidal, written as MSL + separation (mm resolution)."""
    msl = altitude_m - geoid_separation_m
    body = (
        f"GPGGA,{_hhmmss(utc_ns, 3)},{_lat(lat_deg)},{_lon(lon_deg)},{quality},{satellites:02d},"
        f"{hdop:.1f},{msl:.3f},M,{geoid_separation_m:.3f},M,{age_s:.1f},{station:04d}"
    )
    return sentence(body)


def encode_gprmc(
    utc_ns: int,
    lat_deg: float,
    lon_deg: float,
    speed_mps: float,
    course_deg: float,
    *,
    valid: bool = True,
    time_decimals: int = 3,
    position_decimals: int = 7,
    mode: str = "R",
) -> bytes:
    """``$GPRMC``: time, status, position, speed (knots), course, date, magnetic variation, mode."""
    date = time.gmtime(utc_ns // 1_000_000_000)
    body = (
        f"GPRMC,{_hhmmss(utc_ns, time_decimals)},{'A' if valid else 'V'},"
        f"{_lat(lat_deg, position_decimals)},{_lon(lon_deg, position_decimals)},"
        f"{speed_mps / KNOT_MPS:.3f},{_heading(course_deg)},"
        f"{date.tm_mday:02d}{date.tm_mon:02d}{date.tm_year % 100:02d},,,{mode}"
    )
    return sentence(body)


def encode_gphdt(heading_deg: float) -> bytes:
    """``$GPHDT`` true heading to 0.01 degree."""
    return sentence(f"GPHDT,{_heading(heading_deg)},T")


@dataclass(frozen=True)
class NmeaSentence:
    """A checksum-verified sentence split into its address (e.g. ``PASHR``) and fields."""

    address: str
    fields: tuple[str, ...]


def split_sentence(line: bytes | str) -> NmeaSentence:
    """Verify and split one sentence (with or without CRLF); raises :class:`ProtocolError`."""
    text = line.decode("ascii", errors="replace") if isinstance(line, bytes) else line
    text = text.strip()
    if not text.startswith("$"):
        raise ProtocolError(f"NMEA: sentence does not start with '$': {text[:20]!r}")
    star = text.rfind("*")
    if star < 0 or len(text) != star + 3:
        raise ProtocolError(f"NMEA: no '*hh' checksum at the end of {text[:20]!r}")
    body = text[1:star]
    try:
        expected = int(text[star + 1 :], 16)
    except ValueError as exc:
        raise ProtocolError(f"NMEA: checksum field {text[star + 1 :]!r} is not hex") from exc
    got = nmea_checksum(body)
    if got != expected:
        raise ProtocolError(f"NMEA: checksum {got:02X} != {expected:02X} in {body.split(',', 1)[0]}")
    parts = body.split(",")
    return NmeaSentence(parts[0], tuple(parts[1:]))


def _tod_ms(field: str) -> int:
    """``hhmmss[.sss]`` -> milliseconds of the UTC day."""
    if len(field) < 6 or not field[:6].isdigit():
        raise ProtocolError(f"NMEA: bad time field {field!r}")
    h, m, s = int(field[0:2]), int(field[2:4]), int(field[4:6])
    frac = float("0" + field[6:]) if len(field) > 6 else 0.0
    if h > 23 or m > 59 or s > 60:
        raise ProtocolError(f"NMEA: time field {field!r} out of range")
    return (h * 3600 + m * 60 + s) * 1000 + round(frac * 1000)


def _angle(value: str, hemi: str, deg_digits: int, name: str) -> float:
    if len(value) <= deg_digits or hemi not in ("N", "S", "E", "W"):
        raise ProtocolError(f"NMEA: bad {name} {value!r},{hemi!r}")
    deg = int(value[:deg_digits]) + float(value[deg_digits:]) / 60.0
    return -deg if hemi in ("S", "W") else deg


def _float(value: str, name: str) -> float:
    if value == "":
        return _NAN
    try:
        return float(value)
    except ValueError as exc:
        raise ProtocolError(f"NMEA: field {name} {value!r} is not a number") from exc


@dataclass(frozen=True)
class _Attitude:
    tod_ms: int
    heading: float
    roll: float
    pitch: float
    stds: tuple[float, float, float]


@dataclass(frozen=True)
class _Fix:
    tod_ms: int
    lat: float
    lon: float
    alt: float
    quality: int


@dataclass(frozen=True)
class _Rmc:
    tod_ms: int
    date_day_ns: int | None
    speed_mps: float
    course_deg: float


@dataclass
class NmeaStats:
    """What the parser has seen so far."""

    sentences: int = 0
    solutions: int = 0
    bad_checksum: int = 0
    malformed: int = 0
    unsupported: int = 0
    garbage_bytes: int = 0


class NmeaParser:
    """Streaming NMEA parser assembling :class:`InsSolution` from ``$PASHR`` + ``$GPGGA`` (+ RMC)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._att: _Attitude | None = None
        self._fix: _Fix | None = None
        self._rmc: _Rmc | None = None
        self._day_ns: int | None = None
        self._day_tod_ms = 0
        self.stats = NmeaStats()

    def feed(
        self, data: bytes | bytearray | memoryview, *, reference_ns: int | None = None
    ) -> Iterator[tuple[bytes, InsSolution]]:
        """Consume a chunk; yield (sentence that completed the epoch, solution).

        ``reference_ns`` (UTC, default: now) picks the date when no ``$GPRMC`` has given one.
        """
        self._buf += data
        while True:
            nl = self._buf.find(b"\n")
            if nl < 0:
                if len(self._buf) > MAX_SENTENCE:
                    cut = self._buf.rfind(b"$")
                    cut = cut if cut > 0 else len(self._buf)
                    self.stats.garbage_bytes += cut
                    del self._buf[:cut]
                    if len(self._buf) > MAX_SENTENCE:
                        self.stats.garbage_bytes += len(self._buf)
                        self._buf.clear()
                return
            line = bytes(self._buf[: nl + 1])
            del self._buf[: nl + 1]
            start = line.rfind(b"$")
            if start < 0:
                self.stats.garbage_bytes += len(line)
                continue
            self.stats.garbage_bytes += start
            line = line[start:]
            sol = self._line(line, reference_ns)
            if sol is not None:
                yield line, sol

    def _line(self, line: bytes, reference_ns: int | None) -> InsSolution | None:
        try:
            s = split_sentence(line)
        except ProtocolError as exc:
            if "checksum" in str(exc) and "!=" in str(exc):
                self.stats.bad_checksum += 1
            else:
                self.stats.malformed += 1
            return None
        self.stats.sentences += 1
        kind = s.address[-3:] if not s.address.startswith("P") else s.address
        f = s.fields
        try:
            if kind == "PASHR":
                if len(f) < 5:
                    raise ProtocolError("NMEA: PASHR has fewer than 5 fields")
                stds = tuple(_float(f[i], "PASHR accuracy") if len(f) > i else _NAN for i in (6, 7, 8))
                self._att = _Attitude(
                    _tod_ms(f[0]),
                    _float(f[1], "PASHR heading"),
                    _float(f[3], "PASHR roll"),
                    _float(f[4], "PASHR pitch"),
                    (stds[0], stds[1], stds[2]),
                )
            elif kind == "GGA":
                if len(f) < 11:
                    raise ProtocolError("NMEA: GGA has fewer than 11 fields")
                sep = _float(f[10], "GGA geoid separation")
                alt = _float(f[8], "GGA altitude") + (0.0 if math.isnan(sep) else sep)
                self._fix = _Fix(
                    _tod_ms(f[0]),
                    _angle(f[1], f[2], 2, "GGA latitude"),
                    _angle(f[3], f[4], 3, "GGA longitude"),
                    alt,
                    int(f[5] or 0),
                )
            elif kind == "RMC":
                if len(f) < 9:
                    raise ProtocolError("NMEA: RMC has fewer than 9 fields")
                tod = _tod_ms(f[0])
                day_ns = None
                if len(f[8]) == 6 and f[8].isdigit():
                    d, mo, y = int(f[8][:2]), int(f[8][2:4]), 2000 + int(f[8][4:])
                    day_ns = calendar.timegm((y, mo, d, 0, 0, 0)) * 1_000_000_000
                    self._day_ns, self._day_tod_ms = day_ns, tod
                self._rmc = _Rmc(
                    tod, day_ns, _float(f[6], "RMC speed") * KNOT_MPS, _float(f[7], "RMC course")
                )
            elif kind in ("HDT", "VTG", "GSA", "GSV", "ZDA", "GST"):
                return None
            else:
                self.stats.unsupported += 1
                return None
        except (ProtocolError, ValueError, IndexError):
            self.stats.malformed += 1
            return None
        return self._assemble(reference_ns)

    def _utc_ns(self, tod_ms: int, reference_ns: int | None) -> int:
        if self._day_ns is not None:
            day = self._day_ns
            if tod_ms < self._day_tod_ms - 12 * 3_600_000:  # passed midnight since the last date
                day += _DAY_NS
            return day + tod_ms * 1_000_000
        ref = time.time_ns() if reference_ns is None else reference_ns
        day = ref - ref % _DAY_NS
        cand = [day + k * _DAY_NS + tod_ms * 1_000_000 for k in (-1, 0, 1)]
        return min(cand, key=lambda c: abs(c - ref))

    def _assemble(self, reference_ns: int | None) -> InsSolution | None:
        att, fix = self._att, self._fix
        if att is None or fix is None or att.tod_ms != fix.tod_ms:
            return None
        self._att = self._fix = None
        vel = (_NAN, _NAN, _NAN)
        rmc = self._rmc
        if rmc is not None and rmc.tod_ms == att.tod_ms and not math.isnan(rmc.speed_mps):
            c = math.radians(rmc.course_deg)
            vel = (rmc.speed_mps * math.sin(c), rmc.speed_mps * math.cos(c), _NAN)
        self.stats.solutions += 1
        return InsSolution(
            device_time_ns=self._utc_ns(att.tod_ms, reference_ns),
            roll_deg=att.roll,
            pitch_deg=att.pitch,
            yaw_deg=att.heading,
            latitude_deg=fix.lat,
            longitude_deg=fix.lon,
            altitude_m=fix.alt,
            velocity_enu_mps=vel,
            status=fix.quality,
            roll_std_deg=att.stds[0],
            pitch_std_deg=att.stds[1],
            yaw_std_deg=att.stds[2],
        )
