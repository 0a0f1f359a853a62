"""msg_adapters.compressed: CompressedImage (JPEG/PNG, image_transport's format strings) <-> numpy."""
from __future__ import annotations

import array
import struct
import zlib
from typing import Any

import cv2
import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import CompressedImage as RclpyCompressedImage
from std_msgs.msg import Header as RclpyHeader

import msg_adapters
from msg_adapters import CompressedFormat, parse_compressed_format
from msg_adapters.errors import ImageDecodeError, ImageLayoutError, MessageFieldError, UnsupportedEncodingError

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
ROSBAGS_COMPRESSED = TYPESTORE.types["sensor_msgs/msg/CompressedImage"]
ROSBAGS_IMAGE = TYPESTORE.types["sensor_msgs/msg/Image"]
TYPES = {"rclpy": RclpyCompressedImage, "rosbags": ROSBAGS_COMPRESSED}


@pytest.fixture(params=sorted(TYPES))
def msg_type(request: pytest.FixtureRequest) -> Any:
    return TYPES[request.param]


def _textured(shape: tuple[int, ...], seed: int = 0, sigma_px: float = 1.5) -> np.ndarray:
    """Smooth random texture of uint8 (Gaussian-blurred noise, stretched to use the whole range)."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.integers(0, 256, shape, dtype=np.uint8), (0, 0), sigma_px)
    return np.asarray(cv2.normalize(noise, None, 0, 255, cv2.NORM_MINMAX), dtype=np.uint8)


def _raw_msg(msg_type: Any, fmt: str, data: bytes) -> Any:
    """A CompressedImage of ``msg_type`` with ``format`` and ``data`` given as is (data as the class stores it)."""
    if msg_type is RclpyCompressedImage:
        msg = RclpyCompressedImage(header=RclpyHeader(), format=fmt)
        msg.data = data
        return msg
    header = TYPESTORE.types["std_msgs/msg/Header"](stamp=TYPESTORE.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                                    frame_id="")
    return ROSBAGS_COMPRESSED(header=header, format=fmt, data=np.frombuffer(data, dtype=np.uint8))


def _encoded(array_: np.ndarray, ext: str) -> bytes:
    ok, buf = cv2.imencode(ext, array_)
    assert ok
    return buf.tobytes()


@pytest.mark.parametrize(
    ("fmt", "expected"),
    [
        ("rgb8; jpeg compressed bgr8", CompressedFormat("rgb8", "jpeg", "bgr8")),
        ("mono8; jpeg compressed ", CompressedFormat("mono8", "jpeg", "")),
        ("mono16; png compressed ", CompressedFormat("mono16", "png", "")),
        ("bayer_rggb8; png compressed", CompressedFormat("bayer_rggb8", "png", "")),
        ("jpeg", CompressedFormat("", "jpeg", "")),
        (" PNG ", CompressedFormat("", "png", "")),
        ("jpg", CompressedFormat("", "jpeg", "")),
        ("webp", CompressedFormat("", "webp", "")),
        ("", CompressedFormat("", "", "")),
        ("rgb8; JPEG Compressed bgr8", CompressedFormat("rgb8", "jpeg", "bgr8")),
    ],
)
def test_parse_format_reads_image_transport_and_bare_codec_strings(fmt: str, expected: CompressedFormat) -> None:
    assert parse_compressed_format(fmt) == expected


@pytest.mark.parametrize("fmt", ["16UC1; compressedDepth png", "32FC1; compressedDepth", "16UC1; compressedDepth"])
def test_parse_format_rejects_depth_streams(fmt: str) -> None:
    with pytest.raises(UnsupportedEncodingError, match="compressedDepth"):
        parse_compressed_format(fmt)


@pytest.mark.parametrize("fmt", ["rgb8;", "rgb8; jpeg", "a; b; c", "rgb8; jpeg packed bgr8", "rgb8; jpeg compressed bgr8 x"])
def test_parse_format_rejects_unreadable_strings(fmt: str) -> None:
    with pytest.raises(UnsupportedEncodingError, match="CompressedImage.format"):
        parse_compressed_format(fmt)


def test_parse_format_needs_a_string() -> None:
    with pytest.raises(MessageFieldError, match="must be a string"):
        parse_compressed_format(b"jpeg")


@pytest.mark.parametrize("codec", ["png", "jpeg"])
def test_builder_writes_compressed_image_transport_format_strings(msg_type: Any, codec: str) -> None:
    gray, bgr = _textured((12, 16)), _textured((12, 16, 3))
    assert msgs_format(msg_type, gray, codec) == f"mono8; {codec} compressed "
    assert msgs_format(msg_type, bgr, codec) == f"bgr8; {codec} compressed bgr8"


def msgs_format(msg_type: Any, arr: np.ndarray, codec: str) -> str:
    return str(msg_adapters.numpy_to_compressed_image(arr, codec, msg_type).format)


def test_png_round_trip_is_exact_for_gray_and_bgr(msg_type: Any) -> None:
    gray, bgr = _textured((30, 41)), _textured((30, 41, 3), seed=1)
    for arr in (gray, bgr):
        msg = msg_adapters.numpy_to_compressed_image(arr, "png", msg_type, stamp_ns=1_500_000_001, frame_id="cam")
        out = msg_adapters.compressed_image_to_mono8_or_bgr8(msg)
        assert out.dtype == np.uint8 and out.shape == arr.shape
        np.testing.assert_array_equal(out, arr)
        assert msg_adapters.header_stamp_ns(msg) == 1_500_000_001 and msg.header.frame_id == "cam"


def test_jpeg_round_trip_is_close_and_keeps_the_channel_order(msg_type: Any) -> None:
    # colour with smooth chroma: JPEG subsamples chroma 2x2
    gray, bgr = _textured((48, 64)), _textured((48, 64, 3), seed=2, sigma_px=4.0)
    for arr in (gray, bgr):
        out = msg_adapters.compressed_image_to_mono8_or_bgr8(msg_adapters.numpy_to_compressed_image(arr, "jpeg", msg_type))
        assert out.shape == arr.shape
        error = np.abs(out.astype(int) - arr.astype(int)).mean()
        assert error < (1.5 if arr.ndim == 2 else 3.0)  # quality 95: measured 0.9 (gray) and 2.4 (colour) levels
        if arr.ndim == 3:
            assert np.abs(out[:, :, ::-1].astype(int) - arr.astype(int)).mean() > 5 * error  # 27 levels if swapped


def test_png_16_bit_keeps_the_high_byte(msg_type: Any) -> None:
    arr = (np.arange(20 * 10, dtype=np.uint16).reshape(10, 20) * 300).astype(np.uint16)
    msg = msg_adapters.numpy_to_compressed_image(arr, "png", msg_type)
    assert msg.format == "mono16; png compressed "
    np.testing.assert_array_equal(msg_adapters.compressed_image_to_numpy(msg), arr)
    np.testing.assert_array_equal(msg_adapters.compressed_image_to_mono8_or_bgr8(msg), (arr >> 8).astype(np.uint8))


def test_stored_rgb_order_is_reordered_to_bgr(msg_type: Any) -> None:
    bgr = _textured((8, 9, 3), seed=3)
    rgb = np.ascontiguousarray(bgr[:, :, ::-1])
    # a publisher that compressed RGB bytes and said so
    out = msg_adapters.compressed_image_to_mono8_or_bgr8(_raw_msg(msg_type, "rgb8; png compressed rgb8", _encoded(rgb, ".png")))
    np.testing.assert_array_equal(out, bgr)
    # compressed_image_transport converts to BGR first and says bgr8: kept as decoded
    out = msg_adapters.compressed_image_to_mono8_or_bgr8(_raw_msg(msg_type, "rgb8; png compressed bgr8", _encoded(bgr, ".png")))
    np.testing.assert_array_equal(out, bgr)


def test_alpha_is_dropped(msg_type: Any) -> None:
    bgra = _textured((6, 7, 4), seed=4)
    out = msg_adapters.compressed_image_to_mono8_or_bgr8(_raw_msg(msg_type, "bgra8; png compressed bgra8", _encoded(bgra, ".png")))
    np.testing.assert_array_equal(out, bgra[:, :, :3])
    out = msg_adapters.compressed_image_to_mono8_or_bgr8(_raw_msg(msg_type, "rgba8; png compressed rgba8", _encoded(bgra, ".png")))
    np.testing.assert_array_equal(out, bgra[:, :, 2::-1])


def test_bayer_png_is_demosaiced_as_the_raw_image_would_be(msg_type: Any) -> None:
    mosaic = _textured((10, 12), seed=5)
    compressed = _raw_msg(msg_type, "bayer_rggb8; png compressed ", _encoded(mosaic, ".png"))
    raw = msg_adapters.numpy_to_image(mosaic, "bayer_rggb8", ROSBAGS_IMAGE)
    out = msg_adapters.compressed_image_to_mono8_or_bgr8(compressed)
    assert out.shape == (10, 12, 3)
    np.testing.assert_array_equal(out, msg_adapters.image_to_mono8_or_bgr8(raw))


def test_bayer_16_bit_png_is_demosaiced_from_its_high_byte(msg_type: Any) -> None:
    mosaic16 = (_textured((10, 12), seed=8).astype(np.uint16) << 8) | 0x5A
    compressed = _raw_msg(msg_type, "bayer_gbrg16; png compressed ", _encoded(mosaic16, ".png"))
    expected = msg_adapters.image_to_mono8_or_bgr8(msg_adapters.numpy_to_image((mosaic16 >> 8).astype(np.uint8), "bayer_gbrg8",
                                                                               ROSBAGS_IMAGE))
    np.testing.assert_array_equal(msg_adapters.compressed_image_to_mono8_or_bgr8(compressed), expected)


def test_empty_format_decodes_by_the_data_itself(msg_type: Any) -> None:
    gray = _textured((7, 9), seed=9)
    np.testing.assert_array_equal(msg_adapters.compressed_image_to_mono8_or_bgr8(_raw_msg(msg_type, "", _encoded(gray, ".png"))),
                                  gray)


def test_data_as_list_and_array_array_are_read() -> None:
    gray = _textured((5, 6), seed=6)
    data = _encoded(gray, ".png")
    for value in (list(data), array.array("B", data), bytearray(data)):
        msg = RclpyCompressedImage(header=RclpyHeader(), format="png")
        msg.data = value
        np.testing.assert_array_equal(msg_adapters.compressed_image_to_mono8_or_bgr8(msg), gray)


@pytest.mark.parametrize("data", [b"", b"not an image at all", None])
def test_unreadable_data_raises_decode_error(msg_type: Any, data: bytes | None) -> None:
    if data is None:  # a truncated PNG
        data = _encoded(_textured((40, 40), seed=7), ".png")[:60]
    with pytest.raises(ImageDecodeError, match="CompressedImage.data"):
        msg_adapters.compressed_image_to_mono8_or_bgr8(_raw_msg(msg_type, "png", data))


def test_png_header_claiming_a_huge_image_raises_decode_error(msg_type: Any) -> None:
    png = bytearray(_encoded(np.zeros((4, 4), np.uint8), ".png"))
    png[16:24] = struct.pack(">II", 100_000, 100_000)  # IHDR width, height
    png[29:33] = struct.pack(">I", zlib.crc32(bytes(png[12:29])))  # IHDR CRC over type + data
    with pytest.raises(ImageDecodeError, match="claims 100000x100000 pixels"):  # our header check
        msg_adapters.compressed_image_to_mono8_or_bgr8(_raw_msg(msg_type, "png", bytes(png)))
    with pytest.raises(ImageDecodeError, match="cannot be decoded"):  # without it, OpenCV's own limit
        msg_adapters.compressed_image_to_mono8_or_bgr8(_raw_msg(msg_type, "png", bytes(png)), max_pixels=10**11)


def test_depth_stream_is_unsupported_not_decoded(msg_type: Any) -> None:
    msg = _raw_msg(msg_type, "16UC1; compressedDepth png", _encoded(np.zeros((4, 4), np.uint16), ".png"))
    with pytest.raises(UnsupportedEncodingError, match="depth"):
        msg_adapters.compressed_image_to_mono8_or_bgr8(msg)


def test_missing_fields_name_the_field() -> None:
    class NoFormat:
        data = b""

    with pytest.raises(MessageFieldError, match="format"):
        msg_adapters.compressed_image_to_mono8_or_bgr8(NoFormat())


@pytest.mark.parametrize(
    ("arr", "codec", "error"),
    [
        (np.zeros((4, 4), np.uint8), "bmp", UnsupportedEncodingError),
        (np.zeros((4, 4), np.uint16), "jpeg", ImageLayoutError),
        (np.zeros((4, 4, 4), np.uint8), "png", ImageLayoutError),
        (np.zeros((4, 4), np.float32), "png", ImageLayoutError),
        (np.zeros((0, 4), np.uint8), "png", ImageLayoutError),
    ],
)
def test_builder_rejects_what_it_cannot_write(arr: np.ndarray, codec: str, error: type) -> None:
    with pytest.raises(error):
        msg_adapters.numpy_to_compressed_image(arr, codec, ROSBAGS_COMPRESSED)


def test_builder_takes_header_or_stamp_not_both() -> None:
    with pytest.raises(MessageFieldError, match="either header"):
        msg_adapters.numpy_to_compressed_image(np.zeros((4, 4), np.uint8), "png", RclpyCompressedImage,
                                               header=RclpyHeader(), stamp_ns=5)


@pytest.mark.parametrize(
    ("topic", "base", "rectified"),
    [
        ("/cam/image_raw/compressed", "/cam/image_raw", False),
        ("/camera/infra1/image_rect_raw/compressed", "/camera/infra1/image_rect_raw", True),
        ("/cam/image_rect/compressed/", "/cam/image_rect", True),
        ("/cam/image_raw", "/cam/image_raw", False),
        ("/compressed", "/compressed", False),
        ("/cam/compressed_images", "/cam/compressed_images", False),
    ],
)
def test_transport_topics_resolve_to_their_base(topic: str, base: str, rectified: bool) -> None:
    assert msg_adapters.base_image_topic(topic) == base
    assert msg_adapters.is_rectified_topic(topic) is rectified


@pytest.mark.parametrize("codec", ["png", "jpeg"])
@pytest.mark.parametrize("shape", [(48, 64), (480, 752, 3), (1, 7)])
def test_encoded_image_size_reads_the_header(codec, shape):
    from msg_adapters.compressed import encoded_image_size

    rng = np.random.default_rng(0)
    pixels = rng.integers(0, 256, shape, dtype=np.uint8)
    ok, buf = cv2.imencode(".png" if codec == "png" else ".jpg", pixels)
    assert ok and encoded_image_size(buf.ravel()) == (shape[1], shape[0])
    assert encoded_image_size(b"not an image") is None and encoded_image_size(b"\xff\xd8\xff") is None


def test_a_header_claiming_a_huge_image_is_rejected_before_decoding(msg_type):
    """A few bytes claiming 30000x30000 (2.6 GB decoded with OpenCV's default limit) are refused from the header."""
    from msg_adapters.compressed import MAX_DECODED_PIXELS

    data = bytearray(_encoded(np.zeros((8, 8), np.uint8), ".png"))
    data[16:24] = (30000).to_bytes(4, "big") + (30000).to_bytes(4, "big")  # IHDR width, height
    with pytest.raises(ImageDecodeError, match=f"claims 30000x30000 pixels .* more than {MAX_DECODED_PIXELS}: not decoded"):
        msg_adapters.compressed_image_to_mono8_or_bgr8(_raw_msg(msg_type, "mono8; png compressed ", bytes(data)))
    small = _raw_msg(msg_type, "png", _encoded(np.zeros((8, 8), np.uint8), ".png"))
    with pytest.raises(ImageDecodeError, match="claims 8x8 pixels"):
        msg_adapters.compressed_image_to_mono8_or_bgr8(small, max_pixels=63)
    assert msg_adapters.compressed_image_to_mono8_or_bgr8(small, max_pixels=64).shape == (8, 8)


@pytest.mark.parametrize(("ext", "fmt", "error"), [(".webp", "webp", UnsupportedEncodingError),
                                                   (".webp", "jpeg", ImageDecodeError),
                                                   (".tiff", "", ImageDecodeError)])
def test_data_that_is_not_png_or_jpeg_is_refused_before_decoding(msg_type, ext, fmt, error):
    """Other codecs have no header to bound the decoded size by: a few kB of lossless WebP can hold 16000x16000."""
    data = _encoded(np.zeros((16, 16), np.uint8), ext)
    assert cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED).shape[:2] == (16, 16)  # OpenCV would read it
    with pytest.raises(error, match="is not PNG or JPEG data with a readable size header .*: not decoded"):
        msg_adapters.compressed_image_to_mono8_or_bgr8(_raw_msg(msg_type, fmt, data))


def test_a_jpeg_frame_header_after_long_app_segments_is_still_read():
    """The bound cannot be bypassed by putting > 64 KiB of APPn data before the frame header."""
    from msg_adapters.compressed import encoded_image_size

    jpeg = _encoded(np.zeros((16, 24), np.uint8), ".jpg")
    app = b"".join(b"\xff\xe1" + (65535).to_bytes(2, "big") + bytes(65533) for _ in range(3))  # 3 x 64 KiB APP1
    padded = jpeg[:2] + app + jpeg[2:]
    assert encoded_image_size(np.frombuffer(padded, np.uint8)) == (24, 16)
    assert encoded_image_size(padded[: len(app) // 2]) is None  # cut inside the APP data: no frame header


def _mutated_images() -> Any:
    """Valid PNG/JPEG bytes of small gray/colour/16-bit images, then truncated, bit-flipped or with a patched header."""
    from hypothesis import strategies as st

    @st.composite
    def build(draw: Any) -> bytes:
        h, w = draw(st.integers(1, 12)), draw(st.integers(1, 12))
        kind = draw(st.sampled_from(["gray", "bgr", "bgra", "gray16"]))
        ext = draw(st.sampled_from([".png", ".jpg"])) if kind in ("gray", "bgr") else ".png"
        shape = {"gray": (h, w), "bgr": (h, w, 3), "bgra": (h, w, 4), "gray16": (h, w)}[kind]
        dtype = np.uint16 if kind == "gray16" else np.uint8
        pixels = np.random.default_rng(draw(st.integers(0, 1000))).integers(0, 255, shape).astype(dtype)
        data = bytearray(_encoded(pixels, ext))
        action = draw(st.sampled_from(["none", "truncate", "flip", "header"]))
        if action == "truncate":
            del data[draw(st.integers(0, len(data) - 1)):]
        elif action == "flip":
            for _ in range(draw(st.integers(1, 8))):
                data[draw(st.integers(0, len(data) - 1))] ^= 1 << draw(st.integers(0, 7))
        elif action == "header" and ext == ".png":
            data[16:24] = draw(st.binary(min_size=8, max_size=8))
        return bytes(data)

    return build()


FORMATS = ["", "png", "jpeg", "JPEG", "mono8; png compressed ", "bgr8; jpeg compressed bgr8", "rgb8; jpeg compressed rgb8",
           "bayer_rggb8; png compressed ", "bayer_grbg16; png compressed ", "mono16; png compressed ", "16UC1; compressedDepth png",
           "rgba8; png compressed rgba8", "a;b;c", "png compressed x y", "webp", "jpeg compressed"]


def test_random_and_damaged_compressed_images_decode_or_raise_a_domain_error(msg_type: Any) -> None:
    """Whatever the bytes and the format string: a (H, W) or (H, W, 3) uint8 frame, or a ``MsgAdapterError`` (which
    the node turns into a drop), never another exception."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from msg_adapters.errors import MsgAdapterError

    @settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
    @given(data=st.one_of(_mutated_images(), st.binary(max_size=64)), fmt=st.one_of(st.sampled_from(FORMATS), st.text(max_size=12)))
    def check(data: bytes, fmt: str) -> None:
        try:
            frame = msg_adapters.compressed_image_to_mono8_or_bgr8(_raw_msg(msg_type, fmt, data))
        except MsgAdapterError:
            return
        assert frame.dtype == np.uint8 and (frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] == 3))

    check()
