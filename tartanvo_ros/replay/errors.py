"""Errors and warnings of the replay harness: each names the file, topic or time range at fault.

The CLI turns every :class:`ReplayError` into a one-line message and the exit code of its class
(``EXIT_CODE``), so scripts can tell a bad recording from a missing ground truth, and every
:class:`ReplayWarning` into a one-line ``warning:`` message (the run goes on).
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

from tartanvo_ros.errors import TartanVOError


class ReplayError(TartanVOError):
    """Base class of the replay harness's errors."""

    EXIT_CODE = 2
    kept_output: Optional[Path] = None
    """A results folder written despite the error (a replay whose estimate could not be scored), else None."""


class UsageError(ReplayError):
    """An option value that is wrong for every input (a malformed offset, pipeline options that do not fit the
    model): exit code 2, as argparse's usage errors; batch mode stops at it instead of recording it per input."""

    EXIT_CODE = 2


class RecordingError(ReplayError):
    """The input cannot be read: missing, not a bag or EuRoC folder, truncated or corrupt."""

    EXIT_CODE = 3


class NotEuRoCError(RecordingError):
    """A folder that is neither a ROS 2 bag nor a EuRoC ASL folder (``mav0/cam0/data.csv`` missing)."""

    EXIT_CODE = 4


class TopicError(ReplayError):
    """A needed topic is missing or has the wrong message type; the message lists the topics that exist."""

    EXIT_CODE = 5


class GroundTruthError(ReplayError):
    """Ground truth is missing, unreadable or unusable (e.g. an unsupported message type)."""

    EXIT_CODE = 6


class NoOverlapError(GroundTruthError):
    """The estimate and the ground truth share too few stamps (no time overlap within the tolerance)."""

    EXIT_CODE = 7


class DegenerateTrajectoryError(NoOverlapError):
    """The associated poses cannot be aligned: the estimate or the ground truth is stationary or collinear.

    Like too few poses it exits with code 7; a replay keeps its estimate (``failure.json`` says why).
    """


class TrajectoryFileError(ReplayError):
    """An estimate file (TUM, KITTI, EuRoC csv, bag topic) for score mode cannot be read."""

    EXIT_CODE = 8


class OutputError(ReplayError):
    """The results folder cannot be written (or would replace a folder that is not a results folder)."""

    EXIT_CODE = 9


class LiveModeError(ReplayError):
    """Live mode failed: the node did not start, did not match, or stopped answering."""

    EXIT_CODE = 10


class NoFramesError(ReplayError):
    """The recording yielded no usable image frame (all missing, undecodable or filtered out)."""

    EXIT_CODE = 11


class ReplayWarning(UserWarning):
    """A result the harness computes but that is probably not what the user meant; the CLI prints it as a
    ``tartanvo-replay: warning:`` line."""


class GroundTruthFrameWarning(ReplayWarning):
    """The ground truth's messages name a body frame, not a camera frame, and no ``--gt-offset`` was given."""


class EstimateFrameWarning(ReplayWarning):
    """Score mode: an estimate's messages name a body frame, not a camera frame, and no ``--est-offset`` was given."""
