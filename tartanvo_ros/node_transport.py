"""Image transports of the node's input (no rclpy): ``raw`` and image_transport's ``compressed``.

``raw``: ``sensor_msgs/Image`` on ``image``. ``compressed``: ``sensor_msgs/CompressedImage`` (JPEG or PNG) on the
resolved ``image`` topic + ``/compressed`` (``image:=/cam/image_raw`` -> ``/cam/image_raw/compressed``), the name
image_transport's compressed transport publishes. Either decoder returns the pipeline's frame, ``(H, W)`` uint8 gray
or ``(H, W, 3)`` uint8 BGR, or raises :class:`FrameRejected` with the frame's drop reason.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np
import numpy.typing as npt

from msg_adapters import compressed_image_to_mono8_or_bgr8, image_to_mono8_or_bgr8
from msg_adapters.compressed import TRANSPORT_SUFFIX
from msg_adapters.errors import ImageDecodeError, ImageLayoutError, MessageFieldError, UnsupportedEncodingError

from .node_camera import FrameRejected

UInt8Image = npt.NDArray[np.uint8]
Decoder = Callable[[Any], UInt8Image]

_CONVERTERS: Mapping[str, Decoder] = {"raw": image_to_mono8_or_bgr8, "compressed": compressed_image_to_mono8_or_bgr8}


def compressed_topic(image_topic: str) -> str:
    """The compressed transport's topic of a resolved base image topic: ``/cam/image_raw`` -> ``/cam/image_raw/compressed``."""
    return f"{image_topic.rstrip('/')}/{TRANSPORT_SUFFIX}"


def image_decoder(transport: str) -> Decoder:
    """The decode function of ``transport`` (``raw`` or ``compressed``): message -> gray/BGR frame.

    An encoding or CompressedImage format it cannot convert (e.g. ``compressedDepth``) raises
    ``FrameRejected("unsupported_encoding")``; inconsistent, empty or undecodable data ``FrameRejected("bad_image")``.
    """
    if transport not in _CONVERTERS:
        raise ValueError(f"image transport must be one of {sorted(_CONVERTERS)}, got {transport!r}")
    convert = _CONVERTERS[transport]

    def decode(msg: Any) -> UInt8Image:
        try:
            return convert(msg)
        except UnsupportedEncodingError as exc:
            raise FrameRejected("unsupported_encoding", str(exc)) from exc
        except (ImageDecodeError, ImageLayoutError, MessageFieldError) as exc:
            raise FrameRejected("bad_image", str(exc)) from exc

    return decode
