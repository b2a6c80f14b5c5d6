"""Exceptions of the method library. Each names the problem; all derive from CanopycorrError."""

from __future__ import annotations


class CanopycorrError(ValueError):
    """Base class: bad input to the method library."""


class InvalidPointsError(CanopycorrError):
    """A point array has the wrong shape or dtype, or holds NaN/inf."""


class EmptyCloudError(CanopycorrError):
    """A step needs points and got none (or too few)."""


class InsTimelineError(CanopycorrError):
    """INS samples that cannot form a timeline (length mismatch, too few samples, bad values)."""


class NonMonotonicTimeError(InsTimelineError):
    """INS times that decrease or repeat."""


class OutOfCoverageError(InsTimelineError):
    """A query time or distance outside the span the INS samples cover (never extrapolated)."""


class InsGapError(InsTimelineError):
    """A query falls in a gap between INS samples longer than the configured limit."""


class ConfigError(CanopycorrError):
    """A parameter out of its valid range."""
