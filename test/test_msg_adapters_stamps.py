"""msg_adapters.stamps: stamp_ns <-> builtin_interfaces/Time and headers, for rclpy and rosbags classes."""
from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Time as RclpyTime
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Header as RclpyHeader

import msg_adapters
from msg_adapters.errors import MessageFieldError, MsgAdapterError, TimeRangeError

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
FLAVORS = {
    "rclpy": (RclpyTime, RclpyHeader),
    "rosbags": (TYPESTORE.types["builtin_interfaces/msg/Time"], TYPESTORE.types["std_msgs/msg/Header"]),
}


@pytest.fixture(params=sorted(FLAVORS))
def classes(request: pytest.FixtureRequest) -> tuple[Any, Any]:
    return FLAVORS[request.param]


@pytest.mark.parametrize(
    ("stamp_ns", "sec", "nanosec"),
    [(0, 0, 0), (1, 0, 1), (1_700_000_000_123_456_789, 1_700_000_000, 123_456_789), (msg_adapters.MAX_STAMP_NS, 2**31 - 1, 999_999_999)],
)
def test_ns_to_time_and_back(classes: tuple[Any, Any], stamp_ns: int, sec: int, nanosec: int) -> None:
    time_type, _ = classes
    t = msg_adapters.ns_to_time(stamp_ns, time_type)
    assert isinstance(t, time_type)
    assert (t.sec, t.nanosec) == (sec, nanosec)
    assert msg_adapters.time_to_ns(t) == stamp_ns


def test_numpy_integer_stamp_is_accepted(classes: tuple[Any, Any]) -> None:
    t = msg_adapters.ns_to_time(np.int64(2_500_000_000), classes[0])
    assert (t.sec, t.nanosec) == (2, 500_000_000)


@pytest.mark.parametrize("bad", [-1, msg_adapters.MAX_STAMP_NS + 1, 2**70, True, 1.5, "3"])
def test_ns_to_time_rejects_out_of_range_or_non_int(classes: tuple[Any, Any], bad: Any) -> None:
    with pytest.raises(TimeRangeError, match="stamp_ns"):
        msg_adapters.ns_to_time(bad, classes[0])


def test_time_to_ns_rejects_nanosec_overflow(classes: tuple[Any, Any]) -> None:
    with pytest.raises(TimeRangeError, match=r"nanosec = 1000000000"):
        msg_adapters.time_to_ns(classes[0](sec=1, nanosec=1_000_000_000))


def test_time_to_ns_rejects_negative_sec(classes: tuple[Any, Any]) -> None:
    with pytest.raises(TimeRangeError, match=r"sec = -1"):
        msg_adapters.time_to_ns(classes[0](sec=-1, nanosec=0))


def test_time_to_ns_rejects_non_time() -> None:
    with pytest.raises(MessageFieldError, match="no field 'sec'"):
        msg_adapters.time_to_ns(object())


def test_make_header_and_header_stamp_ns(classes: tuple[Any, Any]) -> None:
    _, header_type = classes
    header = msg_adapters.make_header(header_type, 3_000_000_007, "camera_optical")
    assert isinstance(header, header_type)
    assert header.frame_id == "camera_optical"
    assert (header.stamp.sec, header.stamp.nanosec) == (3, 7)

    class Holder:
        pass

    holder = Holder()
    holder.header = header  # type: ignore[attr-defined]
    assert msg_adapters.header_stamp_ns(holder) == 3_000_000_007


def test_make_header_with_namespace_for_a_plain_factory() -> None:
    def factory(**kwargs: Any) -> Any:
        return TYPESTORE.types["std_msgs/msg/Header"](**kwargs)

    header = msg_adapters.make_header(factory, 5, "map", namespace=TYPESTORE.types)
    assert header.stamp.nanosec == 5
    with pytest.raises(MessageFieldError, match="namespace"):
        msg_adapters.make_header(factory, 5, "map")


@settings(max_examples=60, deadline=None)
@given(st.integers(min_value=-(2**65), max_value=2**65))
def test_any_integer_round_trips_or_raises_time_range_error(stamp_ns: int) -> None:
    for time_type, _ in FLAVORS.values():
        try:
            t = msg_adapters.ns_to_time(stamp_ns, time_type)
        except MsgAdapterError as exc:
            assert isinstance(exc, TimeRangeError)
            assert not 0 <= stamp_ns <= msg_adapters.MAX_STAMP_NS
        else:
            assert msg_adapters.time_to_ns(t) == stamp_ns


@settings(max_examples=80, deadline=None)
@given(
    sec=st.one_of(st.integers(-(2**40), 2**40), st.floats(), st.none(), st.text(max_size=2), st.booleans()),
    nanosec=st.one_of(st.integers(-5, 2**33), st.floats(), st.none()),
)
def test_malformed_times_only_raise_msg_adapter_error(sec: Any, nanosec: Any) -> None:
    try:
        stamp_ns = msg_adapters.time_to_ns(SimpleNamespace(sec=sec, nanosec=nanosec))
    except MsgAdapterError:
        return
    assert stamp_ns == sec * 1_000_000_000 + nanosec and 0 <= stamp_ns <= msg_adapters.MAX_STAMP_NS
