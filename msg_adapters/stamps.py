"""``stamp_ns: int`` (nanoseconds since the epoch) <-> ``builtin_interfaces/Time`` and ``std_msgs/Header``."""
from __future__ import annotations

import numbers
import operator
from typing import Any, Callable, TypeVar

from msg_adapters._fields import MsgFactory, Namespace, nested_type
from msg_adapters.errors import MessageFieldError, TimeRangeError

NS_PER_S = 1_000_000_000
INT32_MAX = 2**31 - 1
MAX_STAMP_NS = INT32_MAX * NS_PER_S + NS_PER_S - 1
"""Largest stamp a ``builtin_interfaces/Time`` (``int32 sec``, ``uint32 nanosec``) can hold, in ns."""

T = TypeVar("T")


def time_to_ns(msg_time: object) -> int:
    """Nanoseconds of a ``builtin_interfaces/Time`` (rclpy or rosbags); negative or ``nanosec >= 1e9`` is an error."""
    values: list[int] = []
    for name in ("sec", "nanosec"):
        try:
            value = getattr(msg_time, name)
        except AttributeError:
            raise MessageFieldError(f"{type(msg_time).__name__} has no field '{name}' (not a Time)") from None
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise MessageFieldError(f"Time.{name} must be an integer, got {type(value).__name__} {value!r}")
        values.append(int(value))
    sec, nanosec = values
    if not 0 <= sec <= INT32_MAX:
        raise TimeRangeError(f"Time.sec = {sec} is outside [0, {INT32_MAX}] (stamps before 1970 are not supported)")
    if not 0 <= nanosec < NS_PER_S:
        raise TimeRangeError(f"Time.nanosec = {nanosec} is outside [0, {NS_PER_S - 1}]")
    return sec * NS_PER_S + nanosec


def ns_to_time(stamp_ns: int, time_type: Callable[..., T]) -> T:
    """``time_type(sec=..., nanosec=...)`` for ``stamp_ns`` in ``[0, MAX_STAMP_NS]``; other values are errors."""
    try:
        ns = operator.index(stamp_ns)
    except TypeError:
        raise TimeRangeError(f"stamp_ns must be an int, got {type(stamp_ns).__name__} {stamp_ns!r}") from None
    if isinstance(stamp_ns, bool):
        raise TimeRangeError(f"stamp_ns must be an int, got bool {stamp_ns!r}")
    if not 0 <= ns <= MAX_STAMP_NS:
        raise TimeRangeError(f"stamp_ns = {ns} is outside [0, {MAX_STAMP_NS}] (builtin_interfaces/Time range)")
    sec, nanosec = divmod(ns, NS_PER_S)
    return time_type(sec=sec, nanosec=nanosec)


def make_header(header_type: MsgFactory, stamp_ns: int, frame_id: str, *, namespace: Namespace | None = None) -> Any:
    """A ``std_msgs/Header`` of ``header_type`` with stamp ``stamp_ns`` (ns) and ``frame_id``.

    The Time class comes from ``namespace['builtin_interfaces/msg/Time']`` when given, else from ``header_type``.
    """
    if not isinstance(frame_id, str):
        raise MessageFieldError(f"frame_id must be a str, got {type(frame_id).__name__} {frame_id!r}")
    time_type = nested_type(header_type, "stamp", "builtin_interfaces/msg/Time", namespace)
    return header_type(stamp=ns_to_time(stamp_ns, time_type), frame_id=frame_id)


def header_stamp_ns(msg: object) -> int:
    """``msg.header.stamp`` in nanoseconds (see :func:`time_to_ns`)."""
    try:
        stamp = msg.header.stamp  # type: ignore[attr-defined]
    except AttributeError:
        raise MessageFieldError(f"{type(msg).__name__} has no field 'header.stamp'") from None
    return time_to_ns(stamp)
