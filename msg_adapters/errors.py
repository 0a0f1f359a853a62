"""The package's only error types: every failure of a conversion raises a subclass of :class:`MsgAdapterError`."""
from __future__ import annotations


class MsgAdapterError(ValueError):
    """Base class: a message (or array) cannot be converted; the text names the field and the offending values."""


class MessageFieldError(MsgAdapterError):
    """A message lacks a field or a field has the wrong type or an out-of-range value."""


class UnsupportedEncodingError(MsgAdapterError):
    """``Image.encoding`` is not one of the supported encodings (the message lists them)."""


class ImageLayoutError(MsgAdapterError):
    """Image size, ``step``, ``data`` length or array shape/dtype are inconsistent."""


class ImageDecodeError(MsgAdapterError):
    """``CompressedImage.data`` is empty or not a readable image of its codec (or an array cannot be encoded)."""


class CameraInfoError(MsgAdapterError):
    """CameraInfo is uncalibrated or malformed: K, D, R, P, distortion model, binning or ROI."""


class TimeRangeError(MsgAdapterError):
    """A stamp is negative, has ``nanosec >= 1e9`` or does not fit ``builtin_interfaces/Time``."""


class TransformError(MsgAdapterError):
    """A pose is not a finite rigid 4x4 transform, or a twist/covariance has the wrong shape or values."""
