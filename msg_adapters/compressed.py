"""``sensor_msgs/CompressedImage`` (image_transport's ``compressed`` transport: JPEG or PNG) <-> numpy.

``CompressedImage.format`` is read as compressed_image_transport writes it, ``"<raw encoding>; <codec> compressed
[<stored encoding>]"`` (``"rgb8; jpeg compressed bgr8"``, ``"mono8; png compressed "``), or as a bare codec name
(``"jpeg"``, ``"png"``: other publishers, Foxglove). Pixels are decoded with OpenCV (``cv2.imdecode``), which
stores colour in BGR order; a ``stored`` encoding of ``rgb8``/``rgba8`` (publishers that compressed RGB bytes)
is reordered. ``compressedDepth`` (depth images) is not a camera image and is rejected.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from msg_adapters._fields import MsgFactory, Namespace, get_field, wants_bytes
from msg_adapters.errors import ImageDecodeError, ImageLayoutError, MessageFieldError, UnsupportedEncodingError
from msg_adapters.image import _BAYER_TO_BGR, _check_bayer_size, _cvt, _data_as_uint8, _header_for

UInt8Array = npt.NDArray[np.uint8]

CODECS: tuple[str, ...] = ("jpeg", "png")
"""Codecs :func:`numpy_to_compressed_image` writes and decoding accepts (what image_transport's compressed transport
writes); other data (WebP, TIFF, ...) is refused before decoding, since its size cannot be checked from a header."""
_CODEC_ALIASES = {"jpg": "jpeg"}
TRANSPORT_SUFFIX = "compressed"
"""The name image_transport's compressed transport appends to the base image topic (``/cam/image_raw/compressed``)."""
MAX_DECODED_PIXELS = 64 * 1024 * 1024
"""Default bound on the pixels a PNG or JPEG header may claim (64 Mpx, e.g. 8192x8192): checked before decoding, so
a few kilobytes claiming 30000x30000 are rejected instead of allocating gigabytes."""
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_JPEG_SOF_MARKERS = frozenset((0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF))


def base_image_topic(topic: str) -> str:
    """The image_transport base topic: ``/cam/image_raw/compressed`` -> ``/cam/image_raw``; others unchanged."""
    stripped = topic.rstrip("/")
    head, _, last = stripped.rpartition("/")
    return head if last == TRANSPORT_SUFFIX and head else topic


@dataclass(frozen=True)
class CompressedFormat:
    """A parsed ``CompressedImage.format``: the raw image's encoding (``""`` if not given), the codec (lower case)
    and the encoding of the compressed pixels (``""`` if not given)."""

    source_encoding: str
    codec: str
    stored_encoding: str


def parse_compressed_format(fmt: object) -> CompressedFormat:
    """``"rgb8; jpeg compressed bgr8"`` -> ``CompressedFormat("rgb8", "jpeg", "bgr8")``; ``"png"`` ->
    ``("", "png", "")``. Raises :class:`UnsupportedEncodingError` for ``compressedDepth`` and unreadable strings."""
    if not isinstance(fmt, str):
        raise MessageFieldError(f"CompressedImage.format must be a string, got {type(fmt).__name__}")
    parts = [p.strip() for p in fmt.split(";")]
    if len(parts) == 1:
        source, rest = "", parts[0]
    elif len(parts) == 2:
        source, rest = parts
    else:
        raise UnsupportedEncodingError(f"unreadable CompressedImage.format {fmt!r} (more than one ';')")
    tokens = rest.split()
    if any(t.lower() == "compresseddepth" for t in tokens):
        raise UnsupportedEncodingError(
            f"CompressedImage.format {fmt!r} is a compressedDepth (depth image) stream, not a camera image"
        )
    if len(tokens) <= 1 and not source:  # a bare codec name, or nothing (cv2.imdecode recognises the data itself)
        codec, stored = (tokens[0] if tokens else ""), ""
    elif len(tokens) in (2, 3) and tokens[1].lower() == "compressed":
        codec, stored = tokens[0], tokens[2] if len(tokens) == 3 else ""
    else:
        raise UnsupportedEncodingError(
            f"unreadable CompressedImage.format {fmt!r}; expected e.g. 'jpeg', 'png' or 'rgb8; jpeg compressed bgr8'"
        )
    codec = codec.lower()
    return CompressedFormat(source, _CODEC_ALIASES.get(codec, codec), stored)


def encoded_image_size(data: bytes | UInt8Array) -> tuple[int, int] | None:
    """``(width, height)`` from a PNG's ``IHDR`` or a JPEG's start-of-frame header, without decoding; ``None`` for
    other data (another codec, or no such header in it)."""
    # No copy; a JPEG's frame header may follow any amount of APPn data, so the segments are walked by their lengths.
    head = np.ascontiguousarray(data, dtype=np.uint8).reshape(-1).data if isinstance(data, np.ndarray) else memoryview(data)
    if bytes(head[:8]) == _PNG_SIGNATURE and bytes(head[12:16]) == b"IHDR" and len(head) >= 24:
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    if bytes(head[:2]) != b"\xff\xd8":
        return None
    i = 2
    while i + 4 <= len(head):
        if head[i] != 0xFF:
            return None
        marker = head[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # markers without a length
            i += 2
            continue
        if marker in _JPEG_SOF_MARKERS:
            if i + 9 > len(head):
                return None
            return int.from_bytes(head[i + 7 : i + 9], "big"), int.from_bytes(head[i + 5 : i + 7], "big")
        i += 2 + int.from_bytes(head[i + 2 : i + 4], "big")
    return None


def compressed_image_to_numpy(msg: object, max_pixels: int = MAX_DECODED_PIXELS) -> npt.NDArray[np.uint8] | npt.NDArray[np.uint16]:
    """The decoded pixels as stored: ``(H, W)`` or ``(H, W, 3|4)`` (BGR/BGRA order), uint8 or uint16.

    Raises :class:`ImageDecodeError` when ``data`` is empty, not a readable image of its codec, or its PNG/JPEG
    header claims more than ``max_pixels`` pixels (checked before decoding); :class:`UnsupportedEncodingError` when it
    names another codec and is not PNG or JPEG data (nothing else is decoded: its size could not be bounded first).
    """
    return _decode(msg, parse_compressed_format(get_field(msg, "format")), max_pixels)


def _decode(msg: object, fmt: CompressedFormat, max_pixels: int = MAX_DECODED_PIXELS) -> npt.NDArray[np.uint8] | npt.NDArray[np.uint16]:
    """:func:`compressed_image_to_numpy` of a message whose ``format`` is already parsed (``fmt``)."""
    data = _data_as_uint8(get_field(msg, "data"), "CompressedImage.data")
    if data.size == 0:
        raise ImageDecodeError("CompressedImage.data is empty")
    size = encoded_image_size(data)
    if size is None:
        what = (f"CompressedImage.data ({data.size} bytes, format {get_field(msg, 'format')!r}) is not PNG or JPEG data "
                f"with a readable size header (starts with {data[:8].tobytes()!r}): not decoded")
        if fmt.codec and fmt.codec not in CODECS:
            raise UnsupportedEncodingError(f"{what}; only {' and '.join(CODECS)} are read")
        raise ImageDecodeError(what)
    if size[0] * size[1] > max_pixels:
        raise ImageDecodeError(
            f"CompressedImage header claims {size[0]}x{size[1]} pixels ({data.size} bytes of data), more than "
            f"{max_pixels}: not decoded"
        )
    try:
        pixels = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:  # e.g. a header claiming more pixels than OpenCV accepts
        raise ImageDecodeError(f"CompressedImage.data ({data.size} bytes) cannot be decoded: {exc}") from None
    if pixels is None or pixels.size == 0:
        raise ImageDecodeError(
            f"CompressedImage.data ({data.size} bytes, format {get_field(msg, 'format')!r}) is not a readable "
            f"{fmt.codec or 'compressed'} image"
        )
    if pixels.dtype not in (np.uint8, np.uint16) or pixels.ndim not in (2, 3) or (
        pixels.ndim == 3 and pixels.shape[2] not in (1, 3, 4)
    ):
        raise ImageDecodeError(f"CompressedImage decodes to unsupported pixels: {pixels.dtype} {pixels.shape}")
    if pixels.ndim == 3 and pixels.shape[2] == 1:
        pixels = pixels[:, :, 0]
    return pixels  # type: ignore[return-value]


def compressed_image_to_mono8_or_bgr8(msg: object, max_pixels: int = MAX_DECODED_PIXELS) -> UInt8Array:
    """The pipeline's input from a CompressedImage, as :func:`msg_adapters.image_to_mono8_or_bgr8` for Image:
    ``(H, W)`` uint8 for gray, ``(H, W, 3)`` uint8 BGR for colour.

    16-bit pixels keep their high byte (``value >> 8``); alpha is dropped; a one-channel image whose raw encoding is
    a Bayer pattern (``"bayer_rggb8; png compressed "``, or ``bayer_*16`` after keeping the high byte) is demosaiced
    to BGR. ``max_pixels``: as :func:`compressed_image_to_numpy`.
    """
    fmt = parse_compressed_format(get_field(msg, "format"))
    pixels = _decode(msg, fmt, max_pixels)
    gray8: UInt8Array = (pixels >> 8).astype(np.uint8) if pixels.dtype == np.uint16 else pixels  # type: ignore[assignment]
    if gray8.ndim == 2:
        bayer = fmt.source_encoding[:-2] + "8" if fmt.source_encoding.endswith("16") else fmt.source_encoding
        if bayer in _BAYER_TO_BGR:  # bayer_*8, or bayer_*16 after keeping the high byte
            _check_bayer_size(gray8)
            return _cvt(gray8, _BAYER_TO_BGR[bayer])
        return gray8
    rgb_order = fmt.stored_encoding.startswith("rgb")
    if gray8.shape[2] == 4:
        return _cvt(gray8, cv2.COLOR_RGBA2BGR if rgb_order else cv2.COLOR_BGRA2BGR)
    return _cvt(gray8, cv2.COLOR_RGB2BGR) if rgb_order else gray8


def numpy_to_compressed_image(
    array: npt.NDArray[Any],
    codec: str,
    msg_type: MsgFactory,
    *,
    header: Any = None,
    stamp_ns: int | None = None,
    frame_id: str = "",
    jpeg_quality: int = 95,
    namespace: Namespace | None = None,
) -> Any:
    """A ``sensor_msgs/CompressedImage`` of ``msg_type`` holding ``array`` compressed as compressed_image_transport
    does: ``(H, W)`` uint8 gray (``"mono8; <codec> compressed "``), ``(H, W)`` uint16 (``"mono16; png compressed "``,
    PNG only) or ``(H, W, 3)`` uint8 BGR (``"bgr8; <codec> compressed bgr8"``).

    ``codec`` is one of :data:`CODECS`; the header is ``header``, or built from ``stamp_ns`` (ns) and ``frame_id``.
    """
    if codec not in CODECS:
        raise UnsupportedEncodingError(f"codec must be one of {list(CODECS)}, got {codec!r}")
    if not isinstance(array, np.ndarray):
        raise ImageLayoutError(f"array must be a numpy ndarray, got {type(array).__name__}")
    if array.ndim == 2 and array.dtype == np.uint8:
        fmt = f"mono8; {codec} compressed "
    elif array.ndim == 2 and array.dtype == np.uint16 and codec == "png":
        fmt = "mono16; png compressed "
    elif array.ndim == 3 and array.shape[2] == 3 and array.dtype == np.uint8:
        fmt = f"bgr8; {codec} compressed bgr8"
    else:
        raise ImageLayoutError(
            f"{codec} needs (H, W) uint8, (H, W, 3) uint8 BGR or (png only) (H, W) uint16, got {array.dtype} {array.shape}"
        )
    if array.shape[0] == 0 or array.shape[1] == 0:
        raise ImageLayoutError(f"array has zero size: shape {array.shape}")
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if codec == "jpeg" else []
    ok, encoded = cv2.imencode(".jpg" if codec == "jpeg" else ".png", np.ascontiguousarray(array), params)
    if not ok:
        raise ImageDecodeError(f"OpenCV could not encode a {array.dtype} {array.shape} array as {codec}")
    header = _header_for(msg_type, header, stamp_ns, frame_id, namespace)
    flat = np.asarray(encoded, dtype=np.uint8).reshape(-1)
    if wants_bytes(msg_type):
        msg = msg_type(header=header, format=fmt)
        msg.data = flat.tobytes()  # rclpy's setter copies bytes fast (an ndarray goes element by element)
        return msg
    return msg_type(header=header, format=fmt, data=flat)
