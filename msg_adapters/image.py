"""``sensor_msgs/Image`` <-> numpy for rclpy and rosbags messages, plus the network (BGR) and flow (gray) inputs.

Arrays are ``(height, width)`` for one-channel encodings and ``(height, width, channels)`` otherwise, in the
message's own channel order; 16-bit encodings come back as native-endian ``uint16``.
"""
from __future__ import annotations

import array as pyarray
import sys
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from msg_adapters._fields import MsgFactory, Namespace, get_field, get_int_field, nested_type, wants_bytes
from msg_adapters.errors import ImageLayoutError, MessageFieldError, UnsupportedEncodingError
from msg_adapters.stamps import make_header

UInt8Array = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class EncodingInfo:
    """Pixel layout of one ``Image.encoding``: channels per pixel and bytes per channel (1 or 2)."""

    name: str
    channels: int
    bytes_per_channel: int

    @property
    def bytes_per_pixel(self) -> int:
        """Bytes of one pixel (``channels * bytes_per_channel``)."""
        return self.channels * self.bytes_per_channel


_TABLE: tuple[tuple[str, int, int], ...] = (
    ("mono8", 1, 1),
    ("mono16", 1, 2),
    ("8UC1", 1, 1),
    ("8UC3", 3, 1),
    ("16UC1", 1, 2),
    ("rgb8", 3, 1),
    ("bgr8", 3, 1),
    ("rgba8", 4, 1),
    ("bgra8", 4, 1),
    ("bayer_rggb8", 1, 1),
    ("bayer_bggr8", 1, 1),
    ("bayer_gbrg8", 1, 1),
    ("bayer_grbg8", 1, 1),
    ("yuv422", 2, 1),
    ("uyvy", 2, 1),
    ("yuv422_yuy2", 2, 1),
    ("yuyv", 2, 1),
)
ENCODINGS: dict[str, EncodingInfo] = {name: EncodingInfo(name, c, b) for name, c, b in _TABLE}
"""Supported encodings by name (``yuv422`` = ``uyvy`` byte order U Y0 V Y1; ``yuv422_yuy2`` = ``yuyv``: Y0 U Y1 V)."""

# OpenCV names Bayer codes after the 2nd/3rd pixel of row 1; the *RGGB* aliases name the top-left 2x2 block as ROS does.
_BAYER_TO_BGR = {
    "bayer_rggb8": cv2.COLOR_BayerRGGB2BGR,
    "bayer_bggr8": cv2.COLOR_BayerBGGR2BGR,
    "bayer_gbrg8": cv2.COLOR_BayerGBRG2BGR,
    "bayer_grbg8": cv2.COLOR_BayerGRBG2BGR,
}
_BAYER_TO_GRAY = {
    "bayer_rggb8": cv2.COLOR_BayerRGGB2GRAY,
    "bayer_bggr8": cv2.COLOR_BayerBGGR2GRAY,
    "bayer_gbrg8": cv2.COLOR_BayerGBRG2GRAY,
    "bayer_grbg8": cv2.COLOR_BayerGRBG2GRAY,
}
_YUV_TO_BGR = {
    "yuv422": cv2.COLOR_YUV2BGR_UYVY,
    "uyvy": cv2.COLOR_YUV2BGR_UYVY,
    "yuv422_yuy2": cv2.COLOR_YUV2BGR_YUYV,
    "yuyv": cv2.COLOR_YUV2BGR_YUYV,
}
_YUV_TO_GRAY = {
    "yuv422": cv2.COLOR_YUV2GRAY_UYVY,
    "uyvy": cv2.COLOR_YUV2GRAY_UYVY,
    "yuv422_yuy2": cv2.COLOR_YUV2GRAY_YUYV,
    "yuyv": cv2.COLOR_YUV2GRAY_YUYV,
}
_COLOR_TO_BGR = {"rgb8": cv2.COLOR_RGB2BGR, "rgba8": cv2.COLOR_RGBA2BGR, "bgra8": cv2.COLOR_BGRA2BGR}
_COLOR_TO_GRAY = {
    "rgb8": cv2.COLOR_RGB2GRAY,
    "bgr8": cv2.COLOR_BGR2GRAY,
    "8UC3": cv2.COLOR_BGR2GRAY,
    "rgba8": cv2.COLOR_RGBA2GRAY,
    "bgra8": cv2.COLOR_BGRA2GRAY,
}
_GRAY16 = frozenset({"mono16", "16UC1"})
_GRAY8 = frozenset({"mono8", "8UC1"})


def encoding_info(encoding: object) -> EncodingInfo:
    """Layout of ``encoding``; an unknown one raises :class:`UnsupportedEncodingError` listing the supported ones."""
    info = ENCODINGS.get(encoding) if isinstance(encoding, str) else None
    if info is None:
        raise UnsupportedEncodingError(
            f"unsupported Image.encoding {encoding!r}; supported: {', '.join(ENCODINGS)}"
        )
    return info


def _data_as_uint8(data: object, what: str = "Image.data") -> UInt8Array:
    """A message's ``data`` (``what`` names it in errors) as a 1-D uint8 array, sharing memory with buffers and
    numpy arrays (lists are copied)."""
    if isinstance(data, np.ndarray):
        if data.dtype != np.uint8 or data.ndim != 1:
            raise MessageFieldError(f"{what} must be a 1-D uint8 array, got {data.dtype} with shape {data.shape}")
        return np.ascontiguousarray(data)
    if isinstance(data, (bytes, bytearray, memoryview, pyarray.array)):
        view = memoryview(data)
        if view.itemsize != 1 or not view.c_contiguous:
            raise MessageFieldError(
                f"{what} must be a contiguous byte buffer, got format {view.format!r} itemsize {view.itemsize}"
            )
        return np.frombuffer(view.cast("B"), dtype=np.uint8)
    if isinstance(data, (list, tuple)):
        values = np.asarray(data) if data else np.zeros(0, dtype=np.uint8)
        if values.ndim != 1 or values.dtype.kind not in "ui" or (values.size and (values.min() < 0 or values.max() > 255)):
            raise MessageFieldError(f"{what} list must hold integers in [0, 255]")
        return values.astype(np.uint8)
    raise MessageFieldError(
        f"{what} must be bytes, bytearray, array.array, list or a uint8 ndarray, got {type(data).__name__}"
    )


def _is_bigendian(msg: object) -> bool:
    """``Image.is_bigendian`` as a bool (any nonzero integer or True means big-endian)."""
    value = get_field(msg, "is_bigendian")
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    return get_int_field(msg, "is_bigendian", maximum=255) != 0


def image_to_numpy(msg: object) -> npt.NDArray[np.uint8] | npt.NDArray[np.uint16]:
    """Pixels of a ``sensor_msgs/Image`` as ``(H, W)`` or ``(H, W, C)`` uint8/uint16, honouring ``step`` padding.

    Zero-copy: the result is a view of ``msg.data`` (read-only if ``data`` is ``bytes``) unless ``data`` is a list,
    16-bit data has the non-native byte order (then it is byte-swapped into a new native-endian array) or an odd
    ``step`` (then it is copied into an aligned array OpenCV accepts).
    """
    info = encoding_info(get_field(msg, "encoding"))
    height = get_int_field(msg, "height")
    width = get_int_field(msg, "width")
    step = get_int_field(msg, "step")
    if height == 0 or width == 0:
        raise ImageLayoutError(f"Image has zero size: width={width}, height={height}")
    if info.channels == 2 and width % 2:
        raise ImageLayoutError(f"{info.name} (4:2:2) needs an even width, got width={width}")
    if step < width * info.bytes_per_pixel:
        raise ImageLayoutError(
            f"Image.step={step} < width*bytes_per_pixel = {width}*{info.bytes_per_pixel} for {info.name}"
        )
    data = _data_as_uint8(get_field(msg, "data"))
    if data.size < step * height:
        raise ImageLayoutError(f"Image.data has {data.size} bytes, fewer than step*height = {step}*{height}")
    bigendian = _is_bigendian(msg)
    dtype: np.dtype[Any] = np.dtype(np.uint8)
    if info.bytes_per_channel == 2:
        dtype = np.dtype(">u2" if bigendian else "<u2")
    bpc = info.bytes_per_channel
    shape: tuple[int, ...] = (height, width) if info.channels == 1 else (height, width, info.channels)
    strides: tuple[int, ...] = (step, bpc) if info.channels == 1 else (step, info.bytes_per_pixel, bpc)
    pixels: np.ndarray[Any, Any] = np.ndarray(shape, dtype=dtype, buffer=data, strides=strides)
    if not dtype.isnative:
        return pixels.astype(np.uint16)
    if step % bpc:  # 16-bit rows at odd byte offsets: OpenCV rejects such views ("Step must be a multiple of esz1")
        return np.ascontiguousarray(pixels)
    return pixels


def _header_for(
    msg_type: MsgFactory, header: Any, stamp_ns: int | None, frame_id: str, namespace: Namespace | None
) -> Any:
    """``header`` itself, or a new Header of ``msg_type``'s header class from ``stamp_ns`` (default 0) and ``frame_id``."""
    if header is not None:
        if stamp_ns is not None or frame_id:
            raise MessageFieldError("pass either header or stamp_ns/frame_id, not both")
        return header
    header_type = nested_type(msg_type, "header", "std_msgs/msg/Header", namespace)
    return make_header(header_type, 0 if stamp_ns is None else stamp_ns, frame_id, namespace=namespace)


def numpy_to_image(
    array: npt.NDArray[Any],
    encoding: str,
    msg_type: MsgFactory,
    *,
    header: Any = None,
    stamp_ns: int | None = None,
    frame_id: str = "",
    step: int | None = None,
    namespace: Namespace | None = None,
) -> Any:
    """A ``sensor_msgs/Image`` of ``msg_type`` holding ``array`` (shape/dtype must match ``encoding``).

    ``msg_type``: rclpy or rosbags Image class, or a factory taking every field as a keyword (it gets ``data`` as a
    uint8 ndarray, like rosbags; rclpy classes get ``bytes``, which is much faster to assign). ``step`` (bytes per
    row) defaults to ``width * bytes_per_pixel``; a larger value zero-pads rows. ``is_bigendian`` follows the
    array's byte order (a ``>u2`` array is stored big-endian). The header is ``header``, or built from ``stamp_ns``
    (ns, default 0) and ``frame_id`` with classes from ``msg_type`` or ``namespace``. ``data`` is always a copy.
    """
    info = encoding_info(encoding)
    if not isinstance(array, np.ndarray):
        raise ImageLayoutError(f"array must be a numpy ndarray, got {type(array).__name__}")
    expected = np.uint8 if info.bytes_per_channel == 1 else np.uint16
    if array.dtype.kind != "u" or array.dtype.itemsize != info.bytes_per_channel:
        raise ImageLayoutError(f"{encoding} needs a {np.dtype(expected).name} array, got {array.dtype}")
    if info.channels == 1 and array.ndim == 3 and array.shape[2] == 1:
        array = array[:, :, 0]
    wanted_ndim = 2 if info.channels == 1 else 3
    if array.ndim != wanted_ndim or (info.channels > 1 and array.shape[2] != info.channels):
        wanted = "(H, W)" if info.channels == 1 else f"(H, W, {info.channels})"
        raise ImageLayoutError(f"{encoding} needs an array of shape {wanted}, got {array.shape}")
    height, width = int(array.shape[0]), int(array.shape[1])
    if height == 0 or width == 0:
        raise ImageLayoutError(f"array has zero size: shape {array.shape}")
    if info.channels == 2 and width % 2:
        raise ImageLayoutError(f"{encoding} (4:2:2) needs an even width, got width={width}")
    row_bytes = width * info.bytes_per_pixel
    row_step = row_bytes if step is None else int(step)
    if row_step < row_bytes:
        raise ImageLayoutError(f"step={row_step} < width*bytes_per_pixel = {width}*{info.bytes_per_pixel}")
    bigendian = info.bytes_per_channel == 2 and (
        array.dtype.byteorder == ">" or (array.dtype.byteorder == "=" and sys.byteorder == "big")
    )
    rows = np.ascontiguousarray(array).view(np.uint8).reshape(height, row_bytes)
    if row_step != row_bytes:
        padded = np.zeros((height, row_step), dtype=np.uint8)
        padded[:, :row_bytes] = rows
        rows = padded
    fields = {
        "header": _header_for(msg_type, header, stamp_ns, frame_id, namespace),
        "height": height,
        "width": width,
        "encoding": encoding,
        "is_bigendian": int(bigendian),
        "step": row_step,
    }
    if wants_bytes(msg_type):
        msg = msg_type(**fields)
        msg.data = rows.tobytes()  # rclpy's setter copies bytes fast (an ndarray goes element by element)
        return msg
    flat = rows.reshape(-1)
    return msg_type(**fields, data=flat.copy() if np.shares_memory(flat, array) else flat)


def image_to_bgr8(msg: object) -> UInt8Array:
    """The network's input: ``(H, W, 3)`` uint8 in BGR order.

    Gray (mono8/8UC1) is replicated to 3 channels; 16-bit (mono16/16UC1) keeps the high byte (``value >> 8``, a fixed
    scale, so brightness does not flicker between frames) then is replicated; rgb8/rgba8/bgra8 are reordered and alpha
    dropped; 8UC3 is taken as BGR (OpenCV's convention); Bayer is demosaiced (bilinear) and yuv422/yuyv converted
    with OpenCV (BT.601). bgr8 and 8UC3 return a view of the message data, everything else a new array.
    """
    info = encoding_info(get_field(msg, "encoding"))
    pixels = image_to_numpy(msg)
    name = info.name
    if name in ("bgr8", "8UC3"):
        return pixels  # type: ignore[return-value]
    if name in _COLOR_TO_BGR:
        return _cvt(pixels, _COLOR_TO_BGR[name])
    if name in _BAYER_TO_BGR:
        _check_bayer_size(pixels)
        return _cvt(pixels, _BAYER_TO_BGR[name])
    if name in _YUV_TO_BGR:
        return _cvt(pixels, _YUV_TO_BGR[name])
    return _cvt(_gray8(name, pixels), cv2.COLOR_GRAY2BGR)


def image_to_mono8(msg: object) -> UInt8Array:
    """``(H, W)`` uint8 grayscale (for DIS optical flow).

    mono8/8UC1 return a view; 16-bit keeps the high byte (``value >> 8``); colour uses OpenCV's BT.601 luma
    (``0.299 R + 0.587 G + 0.114 B``); Bayer is demosaiced to gray; yuv422/yuyv return their Y channel.
    """
    info = encoding_info(get_field(msg, "encoding"))
    pixels = image_to_numpy(msg)
    name = info.name
    if name in _COLOR_TO_GRAY:
        return _cvt(pixels, _COLOR_TO_GRAY[name])
    if name in _BAYER_TO_GRAY:
        _check_bayer_size(pixels)
        return _cvt(pixels, _BAYER_TO_GRAY[name])
    if name in _YUV_TO_GRAY:
        return _cvt(pixels, _YUV_TO_GRAY[name])
    return _gray8(name, pixels)


def image_to_mono8_or_bgr8(msg: object) -> UInt8Array:
    """The pipeline's input as recorded: ``(H, W)`` uint8 for gray encodings, ``(H, W, 3)`` uint8 BGR for colour.

    mono8/8UC1 return a view, mono16/16UC1 their high byte (as :func:`image_to_mono8`); every other encoding is
    :func:`image_to_bgr8`. A gray camera thus skips the gray -> BGR -> gray round trip (and 3-channel rectification).
    """
    info = encoding_info(get_field(msg, "encoding"))
    if info.name in _GRAY8 or info.name in _GRAY16:
        return _gray8(info.name, image_to_numpy(msg))
    return image_to_bgr8(msg)


def _gray8(name: str, pixels: npt.NDArray[Any]) -> UInt8Array:
    """The high byte of 16-bit gray (mono16/16UC1), else the 8-bit gray pixels themselves (mono8/8UC1)."""
    if name in _GRAY16:
        return (pixels >> 8).astype(np.uint8)
    return pixels


def _check_bayer_size(pixels: npt.NDArray[Any]) -> None:
    """Demosaicing needs at least one full 2x2 Bayer cell."""
    if pixels.shape[0] < 2 or pixels.shape[1] < 2:
        raise ImageLayoutError(f"Bayer demosaicing needs width and height >= 2, got shape {pixels.shape}")


def _cvt(pixels: npt.NDArray[Any], code: int) -> UInt8Array:
    """``cv2.cvtColor`` typed as uint8."""
    return np.asarray(cv2.cvtColor(pixels, code), dtype=np.uint8)
