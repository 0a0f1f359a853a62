"""Duck-typed access to message fields and construction of rclpy or rosbags messages (internal helpers)."""
from __future__ import annotations

import dataclasses
import functools
import importlib
import numbers
import sys
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from msg_adapters.errors import MessageFieldError

MsgFactory = Callable[..., Any]
"""A message class (rclpy or rosbags) or any callable that takes every field as a keyword argument."""

Namespace = Mapping[str, Any]
"""Message classes by ROS type name, e.g. ``{"std_msgs/msg/Header": Header}``; rosbags' ``typestore.types`` is one."""


def get_field(msg: object, name: str) -> Any:
    """Value of field ``name`` of ``msg``; a missing field raises :class:`MessageFieldError`."""
    try:
        return getattr(msg, name)
    except AttributeError:
        raise MessageFieldError(f"{type(msg).__name__} has no field '{name}'") from None


def get_int_field(msg: object, name: str, *, minimum: int = 0, maximum: int = 2**32 - 1) -> int:
    """Integer field ``name`` checked to lie in ``[minimum, maximum]`` (default: the uint32 range)."""
    value = get_field(msg, name)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise MessageFieldError(f"field '{name}' must be an integer, got {type(value).__name__} {value!r}")
    result = int(value)
    if not minimum <= result <= maximum:
        raise MessageFieldError(f"field '{name}' = {result} is outside [{minimum}, {maximum}]")
    return result


def get_float_array_field(msg: object, names: tuple[str, ...], size: int | None) -> npt.NDArray[np.float64]:
    """Float vector field (first of ``names`` present, e.g. ``("k", "K")`` for ROS 2/ROS 1); ``size`` None = any."""
    for name in names:
        if hasattr(msg, name):
            value = getattr(msg, name)
            break
    else:
        raise MessageFieldError(f"{type(msg).__name__} has no field '{names[0]}'")
    try:
        array = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise MessageFieldError(f"field '{name}' is not a sequence of numbers: {value!r}") from exc
    if size is not None and array.size != size:
        raise MessageFieldError(f"field '{name}' must have {size} elements, got {array.size}")
    return array


def _unwrap(factory: MsgFactory) -> MsgFactory:
    """The callable behind ``functools.partial`` wrappers."""
    while isinstance(factory, functools.partial):
        factory = factory.func
    return factory


def is_rosbags_type(factory: MsgFactory) -> bool:
    """True for rosbags' generated message dataclasses (they carry ``__msgtype__``)."""
    cls = _unwrap(factory)
    return isinstance(cls, type) and dataclasses.is_dataclass(cls) and hasattr(cls, "__msgtype__")


def is_rclpy_type(factory: MsgFactory) -> bool:
    """True for rosidl-generated (rclpy) message classes."""
    cls = _unwrap(factory)
    return isinstance(cls, type) and hasattr(cls, "get_fields_and_field_types")


def nested_type(parent: MsgFactory, field: str, ros_type: str, namespace: Namespace | None) -> MsgFactory:
    """Class of ``parent``'s field ``field`` (ROS type ``ros_type`` like ``std_msgs/msg/Header``).

    Looked up in ``namespace`` when given, else taken from the parent class itself (rclpy: its field-type table,
    rosbags: its dataclass annotations). A plain factory needs ``namespace``.
    """
    if namespace is not None:
        try:
            return namespace[ros_type]  # type: ignore[no-any-return]
        except KeyError:
            raise MessageFieldError(f"namespace has no message type '{ros_type}' (needed for field '{field}')") from None
    cls = _unwrap(parent)
    if not isinstance(cls, type):
        raise _unresolved(cls, field, ros_type)
    return _nested_type_of_class(cls, field, ros_type)


@functools.lru_cache(maxsize=256)
def _nested_type_of_class(cls: type, field: str, ros_type: str) -> MsgFactory:
    """:func:`nested_type` without a namespace, cached per class (imports and annotation lookups are slow)."""
    if is_rclpy_type(cls):
        spec = getattr(cls, "get_fields_and_field_types")().get(field)
        if isinstance(spec, str) and spec.count("/") == 1:
            package, name = spec.split("/")
            return getattr(importlib.import_module(f"{package}.msg"), name)  # type: ignore[no-any-return]
    elif is_rosbags_type(cls):
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if field in fields:
            annotation = fields[field].type
            if isinstance(annotation, type):
                return annotation
            resolved = getattr(sys.modules[cls.__module__], str(annotation), None)
            if isinstance(resolved, type):
                return resolved
    raise _unresolved(cls, field, ros_type)


def _unresolved(cls: object, field: str, ros_type: str) -> MessageFieldError:
    """The error for a nested class that cannot be found without a namespace."""
    return MessageFieldError(
        f"cannot find the class of field '{field}' ({ros_type}) of {getattr(cls, '__name__', cls)!r}; "
        "pass namespace= (e.g. a rosbags typestore's .types)"
    )


def wants_bytes(factory: MsgFactory) -> bool:
    """True where ``uint8[]`` data should be passed as ``bytes`` (rclpy); rosbags and plain factories get ndarray."""
    return is_rclpy_type(factory)

