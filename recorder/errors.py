"""The root of the recorder's exceptions: every error about a log, a sensor or an import."""

from __future__ import annotations

from canopycorr.errors import CanopycorrError


class RecorderError(CanopycorrError):
    """Bad input or a failed operation in the recorder (log format, sources, imports, simulator)."""


__all__ = ["RecorderError"]
