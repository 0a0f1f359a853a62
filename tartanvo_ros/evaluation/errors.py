"""Errors of the evaluation package: specific types for input that cannot be scored or read.

Each is also a ``ValueError`` (what the evaluation functions raised before), so existing callers keep working;
the replay harness turns them into its own errors (:mod:`tartanvo_ros.replay.errors`).
"""
from __future__ import annotations

from typing import Optional

from tartanvo_ros.errors import TartanVOError


class EvaluationError(TartanVOError, ValueError):
    """Base class of the evaluation's errors."""


class DegeneratePointSetError(EvaluationError):
    """Points that cannot be aligned: all at one place (a stationary trajectory) or on one line (collinear).

    ``source_spread`` / ``target_spread``: how each point set is degenerate (``"all at one point"``,
    ``"all on one line"``), None where that set is not.
    """

    def __init__(self, message: str, source_spread: Optional[str] = None, target_spread: Optional[str] = None) -> None:
        super().__init__(message)
        self.source_spread = source_spread
        self.target_spread = target_spread


class StampRangeError(EvaluationError):
    """A time stamp outside the range of int64 nanoseconds (about +-292 years around 1970)."""
