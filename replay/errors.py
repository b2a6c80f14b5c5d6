"""The root of the replay's exceptions: every error about a replay, its outputs or a golden file."""

from __future__ import annotations

from canopycorr.errors import CanopycorrError


class ReplayError(CanopycorrError):
    """Bad input or a failed operation in the replay (drive input, viewer, golden files, workers)."""


class ReplayInputError(ReplayError):
    """A drive that cannot be replayed as asked (no LiDAR, no INS, unknown model, bad range)."""


class NoInsError(ReplayInputError):
    """The drive holds no INS data (a LiDAR-only capture)."""


__all__ = ["NoInsError", "ReplayError", "ReplayInputError"]
