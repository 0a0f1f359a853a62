"""Errors of the tartanvo_ros package: one base type, specific subclasses with messages that name the problem."""
from __future__ import annotations


class TartanVOError(Exception):
    """Base class of every error raised by tartanvo_ros."""


class CheckpointError(TartanVOError):
    """A checkpoint file is missing, unreadable, unsafe, or does not fit the network."""


class InputError(TartanVOError, ValueError):
    """An image, intrinsics or timestamp handed to the pipeline is unusable (the message says which and why)."""
