"""The hook through which extra stages see every band scan of a replay.

:func:`replay.engine.run_replay` calls ``stage.add(band, timeline)`` after each band scan is cut
and ``stage.finish(timeline)`` at the end. The offline prescription twin
(:class:`replay.prescription_stage.PrescriptionStage`) is one such stage, the live prescriber
another; the default replay has none, so it pays nothing for them.
"""

from __future__ import annotations

from typing import Protocol

from canopycorr.timeline import InsTimeline
from replay.band import BandScan


class BandStage(Protocol):
    """Sees every band scan in order, then the end of the drive."""

    def add(self, band: BandScan, timeline: InsTimeline) -> None: ...

    def finish(self, timeline: InsTimeline) -> None: ...


__all__ = ["BandStage"]
