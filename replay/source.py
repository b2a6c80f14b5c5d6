"""Where a replay's data comes from: the protocol the engine reads through, and a recorded drive.

:class:`ScanSource` is everything :func:`replay.engine.run_replay` asks of its input, so one
engine serves a recorded drive and, later, a live one (the recorder's stream):

- ``label``: how errors name the input (a drive's path);
- ``recover``: whether damaged stretches are skipped (a recover-mode read);
- ``info``: the :class:`~replay.drive_info.DriveFacts` (mount, LiDAR model, site, metadata, damage);
- ``times()``: the LiDAR time base, the INS samples on device time (None: no INS) and the notes on
  the clocks (:class:`~replay.timebase.DriveTimes`), from which the engine builds the timeline;
- ``simulated``: whether truth poses come with the data (then trees are scored);
- ``window_ns(window)``: a relative ``--start``/``--end`` as absolute log times;
- ``scans(...)``: the decoded rotations in order, with device times;
- ``truth_window()``: the lazy window over the truth poses the trees are scored against;
- ``lidar_count()``: rotations to expect (None: unknown), for progress;
- ``scan_timeline(built)``: the INS timeline for the scan just read: a file's is the one the
  engine built from ``times()`` (``built``, the same for every scan), a live stream's grows.

:class:`DriveSource` is the recorded drive: :meth:`DriveSource.open` opens the file once (summary,
metadata, integrity) and keeps what it read in a frozen :class:`~replay.messages.DriveFile`
record, which every later pass (position packets, INS, scans, truth) reads through instead of
parsing the summary again. It holds no open file between passes, so it pickles to worker
processes and needs no closing.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol

from canopycorr.timeline import InsTimeline
from recorder import logformat as lf
from recorder.devicetime import LidarTimeBase
from recorder.reading import DriveReadError, drive_integrity, open_drive
from recorder.stopping import STOP
from replay.decode_worker import Decoding, scans_in_worker
from replay.drive_info import DriveFacts, drive_facts
from replay.lidar import Scan, TimeRange, iter_scans, window_ns
from replay.messages import DriveFile
from replay.timebase import DriveTimes, drive_times
from replay.truth_window import TruthWindow, has_truth


class ScanSource(Protocol):
    """What the replay engine needs from its input (see the module docstring)."""

    @property
    def label(self) -> str: ...

    @property
    def recover(self) -> bool: ...

    @property
    def info(self) -> DriveFacts: ...

    @property
    def simulated(self) -> bool: ...

    def times(self) -> DriveTimes: ...

    def window_ns(self, window: TimeRange) -> tuple[int | None, int | None]: ...

    def scans(
        self,
        *,
        start_ns: int | None,
        end_ns: int | None,
        model: str | None,
        time_base: LidarTimeBase | None,
        in_worker: bool = False,
    ) -> Iterator[Scan]: ...

    def truth_window(self, *, fed: bool = False) -> TruthWindow | None: ...

    def lidar_count(self) -> int | None: ...

    def scan_timeline(self, built: InsTimeline | None) -> InsTimeline | None: ...


class DriveSource:
    """A recorded drive, opened once: its file record, facts and (computed once) device times."""

    def __init__(self, file: DriveFile, info: DriveFacts) -> None:
        self.file = file
        self._info = info
        self._ahead: tuple[tuple[int | None, int | None, str | None], Decoding] | None = None
        self._handed_over: Decoding | None = None  # taken up by scans(): closed here too, in case

    @classmethod
    def open(cls, path: str | Path, *, recover: bool = False) -> DriveSource:
        """Open ``path`` once: the summary (plain mode), the integrity check, the metadata.

        A file that cannot be read as asked fails here (:class:`recorder.reading.DriveReadError`,
        or :class:`~replay.errors.ReplayInputError` for bad metadata), before any output.
        """
        with open_drive(path, recover=recover) as drive:
            damage = drive_integrity(drive)
            meta = drive.metadata()
            summary = None if drive.recover else drive.summary
        return cls(DriveFile(Path(path), recover, summary), drive_facts(path, meta, damage))

    @property
    def path(self) -> Path:
        return self.file.path

    @property
    def label(self) -> str:
        return str(self.file.path)

    @property
    def recover(self) -> bool:
        return self.file.recover

    @property
    def info(self) -> DriveFacts:
        return self._info

    @property
    def damage(self) -> tuple[str, ...]:
        return self._info.damage

    @functools.cached_property
    def simulated(self) -> bool:
        """Whether the drive holds truth poses (from the summary statistics when it has them)."""
        return has_truth(self.file)

    def times(self) -> DriveTimes:
        """The device times (:func:`replay.timebase.drive_times`), resolved on first use only."""
        return self._times

    @functools.cached_property
    def _times(self) -> DriveTimes:
        if self._ahead is not None:
            times = self._ahead[1].times()
            if times is not None:
                return times
            self.close_ahead()  # it could not: resolved here, where the error is said
        return drive_times(self.file)

    def decode_ahead(self, *, start_ns: int | None, end_ns: int | None, model: str | None) -> None:
        """Start the decoding process now, before this process needs the scans: it resolves the
        device times itself (:meth:`times` then takes them from it) and decodes ahead while this
        process opens the recording (:class:`replay.decode_worker.Decoding`). :meth:`scans` with
        the same window and model, in a worker, continues it; anything else ends it."""
        self.close_ahead()
        # Shielded: a stop signal is raised once the decoding is held here, so close_ahead ends it.
        # On a simulated drive the process hands on the truth of the chunks it reads, too.
        with STOP.shielded("the decoding process"):
            decoding = Decoding(
                self.file,
                start_ns=start_ns,
                end_ns=end_ns,
                model=model,
                with_times=True,
                with_truth=self.simulated,
            )
            self._ahead = ((start_ns, end_ns, model), decoding)

    def close_ahead(self) -> None:
        """End a decoding started ahead (no-op without one): not taken up, or taken up by
        :meth:`scans` but never iterated (a generator never started runs no ``finally``)."""
        for decoding in (self._ahead[1] if self._ahead is not None else None, self._handed_over):
            if decoding is not None:
                decoding.close()  # again is a no-op
        self._ahead = self._handed_over = None

    def window_ns(self, window: TimeRange) -> tuple[int | None, int | None]:
        return window_ns(self.file, window)

    def scans(
        self,
        *,
        start_ns: int | None = None,
        end_ns: int | None = None,
        model: str | None = None,
        time_base: LidarTimeBase | None = None,
        in_worker: bool = False,
    ) -> Iterator[Scan]:
        """Decoded rotations; ``in_worker`` decodes them in a process of its own
        (:mod:`replay.decode_worker`; ``canopycorr replay`` does beside tree workers)."""
        ahead = self._ahead
        resolved = self.__dict__.get("_times")  # the device times, when taken from it
        same = ahead is not None and ahead[0] == (start_ns, end_ns, model)
        if in_worker and same and resolved is not None and time_base is resolved.lidar:
            assert ahead is not None
            self._ahead, self._handed_over = None, ahead[1]
            return ahead[1].scans()
        self.close_ahead()
        if not in_worker:
            return iter_scans(self.file, start_ns=start_ns, end_ns=end_ns, model=model, time_base=time_base)
        return scans_in_worker(self.file, start_ns=start_ns, end_ns=end_ns, model=model, time_base=time_base)

    def truth_window(self, *, fed: bool = False) -> TruthWindow | None:
        """A fresh lazy window over the truth poses; None on a drive without truth. ``fed``: the
        engine's window, which takes the poses the decoding started ahead hands on (when it does;
        its first caller only), so the file is not read for them a second time."""
        if not self.simulated:
            return None
        ahead = self._ahead[1] if self._ahead is not None else None
        feed = ahead.take_truth_feed() if fed and ahead is not None else None
        return TruthWindow(self.file, feed=feed)

    def scan_timeline(self, built: InsTimeline | None) -> InsTimeline | None:
        """The timeline built from all the drive's INS samples, for every scan."""
        return built

    def lidar_count(self) -> int | None:
        """Rotations in the file from the summary (None in recover mode)."""
        if self.file.recover:
            return None
        count = self.file.message_count(lf.TOPIC_VELODYNE_PACKETS)
        if count is None:
            raise DriveReadError(f"{self.file.path}: the summary holds no statistics")
        return count


def as_source(drive: DriveSource | str | Path, *, recover: bool = False) -> DriveSource:
    """A source as it is, or the drive at a path opened once (``recover`` only for a path)."""
    return drive if isinstance(drive, DriveSource) else DriveSource.open(drive, recover=recover)
