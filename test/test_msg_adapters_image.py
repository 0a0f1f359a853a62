"""msg_adapters.image: Image <-> numpy, BGR/gray helpers, for rclpy and rosbags Image classes."""
from __future__ import annotations

import array
import sys
from types import SimpleNamespace
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import Image as RclpyImage
from std_msgs.msg import Header as RclpyHeader

import msg_adapters
from msg_adapters.errors import ImageLayoutError, MessageFieldError, MsgAdapterError, UnsupportedEncodingError

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
ROSBAGS_IMAGE = TYPESTORE.types["sensor_msgs/msg/Image"]
ROSBAGS_HEADER = TYPESTORE.types["std_msgs/msg/Header"]
ROSBAGS_TIME = TYPESTORE.types["builtin_interfaces/msg/Time"]
IMAGE_TYPES = {"rclpy": RclpyImage, "rosbags": ROSBAGS_IMAGE}
ALL_ENCODINGS = sorted(msg_adapters.ENCODINGS)
LITTLE_ENDIAN_HOST = sys.byteorder == "little"


@pytest.fixture(params=sorted(IMAGE_TYPES))
def image_type(request: pytest.FixtureRequest) -> Any:
    return IMAGE_TYPES[request.param]


def make_msg(image_type: Any, **fields: Any) -> Any:
    """An Image of ``image_type`` with a zero header and the given fields."""
    if image_type is RclpyImage:
        return RclpyImage(header=RclpyHeader(), **fields)
    return ROSBAGS_IMAGE(header=ROSBAGS_HEADER(stamp=ROSBAGS_TIME(sec=0, nanosec=0), frame_id=""), **fields)


def random_pixels(encoding: str, height: int, width: int, seed: int = 0) -> np.ndarray[Any, Any]:
    info = msg_adapters.encoding_info(encoding)
    rng = np.random.default_rng(seed)
    dtype = np.uint8 if info.bytes_per_channel == 1 else np.uint16
    shape = (height, width) if info.channels == 1 else (height, width, info.channels)
    return rng.integers(0, np.iinfo(dtype).max + 1, size=shape, dtype=dtype)


def raw_message(encoding: str, height: int, width: int, step: int, data: Any, bigendian: int = 0) -> Any:
    """A rosbags Image built field by field (any data container)."""
    return make_msg(
        ROSBAGS_IMAGE, height=height, width=width, encoding=encoding, is_bigendian=bigendian, step=step, data=data
    )


def reference_decode(encoding: str, height: int, width: int, step: int, data: bytes, bigendian: bool) -> np.ndarray[Any, Any]:
    """Independent pure-Python decoder (per pixel) used as ground truth."""
    info = msg_adapters.encoding_info(encoding)
    bpc, ch = info.bytes_per_channel, info.channels
    order = "big" if bigendian else "little"
    values = [
        [
            [int.from_bytes(data[r * step + (c * ch + k) * bpc : r * step + (c * ch + k + 1) * bpc], order) for k in range(ch)]
            for c in range(width)
        ]
        for r in range(height)
    ]
    out = np.array(values, dtype=np.uint8 if bpc == 1 else np.uint16)
    return out[:, :, 0] if ch == 1 else out


# --- round trips ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("encoding", ALL_ENCODINGS)
@pytest.mark.parametrize("extra_step", [0, 3])
def test_round_trip_every_encoding(image_type: Any, encoding: str, extra_step: int) -> None:
    pixels = random_pixels(encoding, 5, 6, seed=len(encoding))
    info = msg_adapters.encoding_info(encoding)
    step = 6 * info.bytes_per_pixel + extra_step
    msg = msg_adapters.numpy_to_image(pixels, encoding, image_type, step=step, stamp_ns=42, frame_id="cam")
    assert isinstance(msg, image_type)
    assert (msg.height, msg.width, msg.step, msg.encoding) == (5, 6, step, encoding)
    assert len(msg.data) == step * 5
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (0, 42, "cam")
    back = msg_adapters.image_to_numpy(msg)
    assert back.dtype == pixels.dtype and back.dtype.isnative
    np.testing.assert_array_equal(back, pixels)
    np.testing.assert_array_equal(
        back, reference_decode(encoding, 5, 6, step, bytes(msg.data), bool(msg.is_bigendian))
    )
    cv2.resize(back, (3, 2))  # OpenCV accepts the layout (16-bit rows at an odd step are copied, not viewed)


class SpyImage(RclpyImage):  # type: ignore[misc]
    """rclpy Image that records the type of every value assigned to ``data``."""

    assigned: list[type] = []

    def _set_data(self, value: Any) -> None:
        SpyImage.assigned.append(type(value))
        RclpyImage.data.fset(self, value)

    data = property(RclpyImage.data.fget, _set_data)


def test_rclpy_gets_bytes_and_rosbags_gets_uint8_array() -> None:
    pixels = random_pixels("rgb8", 2, 3)
    SpyImage.assigned.clear()
    msg = msg_adapters.numpy_to_image(pixels, "rgb8", SpyImage)
    assert SpyImage.assigned[-1] is bytes  # bytes, not an ndarray (200x slower in rclpy's setter)
    np.testing.assert_array_equal(msg_adapters.image_to_numpy(msg), pixels)
    rosbags_msg = msg_adapters.numpy_to_image(pixels, "rgb8", ROSBAGS_IMAGE)
    assert isinstance(rosbags_msg.data, np.ndarray) and rosbags_msg.data.dtype == np.uint8
    assert not np.shares_memory(rosbags_msg.data, pixels)
    TYPESTORE.serialize_cdr(rosbags_msg, ROSBAGS_IMAGE.__msgtype__)  # serialisable as written to a bag


def test_factory_receives_uint8_data() -> None:
    received: dict[str, Any] = {}

    def factory(**fields: Any) -> Any:
        received.update(fields)
        return ROSBAGS_IMAGE(**fields)

    msg = msg_adapters.numpy_to_image(random_pixels("mono8", 2, 2), "mono8", factory, namespace=TYPESTORE.types)
    assert isinstance(received["data"], np.ndarray)
    assert msg.width == 2


def test_padding_bytes_are_ignored(image_type: Any) -> None:
    pixels = random_pixels("rgb8", 3, 4)
    padded = np.full((3, 4 * 3 + 5), 0xAB, dtype=np.uint8)
    padded[:, :12] = pixels.reshape(3, 12)
    msg = make_msg(image_type, height=3, width=4, encoding="rgb8", is_bigendian=0, step=17, data=padded.tobytes())
    np.testing.assert_array_equal(msg_adapters.image_to_numpy(msg), pixels)


def test_big_endian_mono16(image_type: Any) -> None:
    pixels = np.array([[0x0102, 0xFF00, 0x1234], [0, 1, 0xFFFF]], dtype=np.uint16)
    msg = make_msg(image_type, height=2, width=3, encoding="mono16", is_bigendian=1, step=6, data=pixels.astype(">u2").tobytes())
    back = msg_adapters.image_to_numpy(msg)
    assert back.dtype == np.dtype("=u2")
    np.testing.assert_array_equal(back, pixels)
    # numpy_to_image keeps a big-endian array's byte order and says so.
    out = msg_adapters.numpy_to_image(pixels.astype(">u2"), "mono16", image_type)
    assert out.is_bigendian == 1
    assert bytes(out.data) == pixels.astype(">u2").tobytes()
    native = msg_adapters.numpy_to_image(pixels, "16UC1", image_type)
    assert native.is_bigendian == int(not LITTLE_ENDIAN_HOST)
    np.testing.assert_array_equal(msg_adapters.image_to_numpy(native), pixels)


@pytest.mark.parametrize("container", ["bytes", "bytearray", "array", "list", "ndarray", "memoryview"])
def test_data_containers(container: str) -> None:
    pixels = random_pixels("bgra8", 3, 2)
    raw = pixels.tobytes()
    data: Any = {
        "bytes": raw,
        "bytearray": bytearray(raw),
        "array": array.array("B", raw),
        "list": list(raw),
        "ndarray": np.frombuffer(raw, dtype=np.uint8).copy(),
        "memoryview": memoryview(raw),
    }[container]
    msg = SimpleNamespace(height=3, width=2, encoding="bgra8", is_bigendian=0, step=8, data=data)
    np.testing.assert_array_equal(msg_adapters.image_to_numpy(msg), pixels)


# --- zero copy -----------------------------------------------------------------------------------------------


def test_zero_copy_for_numpy_backed_rosbags_message() -> None:
    msg = msg_adapters.numpy_to_image(random_pixels("bgr8", 4, 5), "bgr8", ROSBAGS_IMAGE, step=18)
    for view in (msg_adapters.image_to_numpy(msg), msg_adapters.image_to_bgr8(msg)):
        assert np.shares_memory(view, msg.data)
    gray = msg_adapters.numpy_to_image(random_pixels("mono8", 4, 5), "mono8", ROSBAGS_IMAGE)
    assert np.shares_memory(msg_adapters.image_to_mono8(gray), gray.data)


def test_zero_copy_for_rclpy_array_data() -> None:
    msg = msg_adapters.numpy_to_image(random_pixels("mono16", 4, 5), "mono16", RclpyImage)
    view = msg_adapters.image_to_numpy(msg)
    assert np.shares_memory(view, np.frombuffer(msg.data, dtype=np.uint8))


def test_big_endian_data_is_copied_into_native_order() -> None:
    pixels = random_pixels("mono16", 2, 2)
    msg = msg_adapters.numpy_to_image(pixels.astype(">u2"), "mono16", ROSBAGS_IMAGE)
    assert not np.shares_memory(msg_adapters.image_to_numpy(msg), msg.data)


# --- BGR / gray helpers --------------------------------------------------------------------------------------


def test_bgr8_from_gray_replicates(image_type: Any) -> None:
    gray = random_pixels("mono8", 3, 4)
    for encoding in ("mono8", "8UC1"):
        bgr = msg_adapters.image_to_bgr8(msg_adapters.numpy_to_image(gray, encoding, image_type))
        assert bgr.shape == (3, 4, 3) and bgr.dtype == np.uint8
        for c in range(3):
            np.testing.assert_array_equal(bgr[:, :, c], gray)


def test_16bit_keeps_high_byte(image_type: Any) -> None:
    pixels = np.array([[0x0000, 0x00FF, 0x0100], [0x12FF, 0xFF00, 0xFFFF]], dtype=np.uint16)
    expected = np.array([[0x00, 0x00, 0x01], [0x12, 0xFF, 0xFF]], dtype=np.uint8)
    for encoding in ("mono16", "16UC1"):
        msg = msg_adapters.numpy_to_image(pixels, encoding, image_type)
        np.testing.assert_array_equal(msg_adapters.image_to_mono8(msg), expected)
        np.testing.assert_array_equal(msg_adapters.image_to_bgr8(msg), np.repeat(expected[:, :, None], 3, axis=2))


def test_mono8_or_bgr8_keeps_gray_gray_and_turns_colour_into_bgr(image_type: Any) -> None:
    gray = random_pixels("mono8", 3, 4)
    for encoding in ("mono8", "8UC1"):
        out = msg_adapters.image_to_mono8_or_bgr8(msg_adapters.numpy_to_image(gray, encoding, image_type))
        assert out.shape == (3, 4) and out.dtype == np.uint8
        np.testing.assert_array_equal(out, gray)
    wide = (gray.astype(np.uint16) << 8) | 0x7F
    for encoding in ("mono16", "16UC1"):
        out = msg_adapters.image_to_mono8_or_bgr8(msg_adapters.numpy_to_image(wide, encoding, image_type))
        np.testing.assert_array_equal(out, gray)
    bgr = random_pixels("bgr8", 3, 4)
    for encoding, pixels in (("bgr8", bgr), ("rgb8", bgr[:, :, ::-1])):
        msg = msg_adapters.numpy_to_image(np.ascontiguousarray(pixels), encoding, image_type)
        np.testing.assert_array_equal(msg_adapters.image_to_mono8_or_bgr8(msg), bgr)
    bayer = msg_adapters.numpy_to_image(random_pixels("mono8", 4, 4), "bayer_rggb8", image_type)
    assert msg_adapters.image_to_mono8_or_bgr8(bayer).shape == (4, 4, 3)  # a colour camera: demosaiced to BGR


def test_mono8_or_bgr8_is_a_view_of_mono8_data() -> None:
    gray = msg_adapters.numpy_to_image(random_pixels("mono8", 4, 5), "mono8", ROSBAGS_IMAGE)
    assert np.shares_memory(msg_adapters.image_to_mono8_or_bgr8(gray), gray.data)


def test_colour_to_bgr8(image_type: Any) -> None:
    bgr = random_pixels("bgr8", 3, 4)
    alpha = random_pixels("mono8", 3, 4, seed=9)[:, :, None]
    cases = {
        "bgr8": bgr,
        "8UC3": bgr,
        "rgb8": bgr[:, :, ::-1],
        "bgra8": np.concatenate([bgr, alpha], axis=2),
        "rgba8": np.concatenate([bgr[:, :, ::-1], alpha], axis=2),
    }
    for encoding, pixels in cases.items():
        msg = msg_adapters.numpy_to_image(np.ascontiguousarray(pixels), encoding, image_type)
        out = msg_adapters.image_to_bgr8(msg)
        assert out.shape == (3, 4, 3) and out.dtype == np.uint8, encoding
        np.testing.assert_array_equal(out, bgr, err_msg=encoding)
        np.testing.assert_array_equal(msg_adapters.image_to_mono8(msg), cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY))


def mosaic(bgr: np.ndarray[Any, Any], pattern: str) -> np.ndarray[Any, Any]:
    """Bayer mosaic of ``bgr``; ``pattern`` names the top-left 2x2 cell row-major (ROS naming), e.g. 'rggb'."""
    channel = {"b": 0, "g": 1, "r": 2}
    out = np.zeros(bgr.shape[:2], dtype=np.uint8)
    for i, letter in enumerate(pattern):
        dy, dx = divmod(i, 2)
        out[dy::2, dx::2] = bgr[dy::2, dx::2, channel[letter]]
    return out


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_recovers_a_flat_colour_and_matches_cvtcolor(image_type: Any, pattern: str) -> None:
    flat = np.zeros((8, 10, 3), dtype=np.uint8)
    flat[:] = (10, 120, 230)  # B, G, R
    msg = msg_adapters.numpy_to_image(mosaic(flat, pattern), f"bayer_{pattern}8", image_type)
    out = msg_adapters.image_to_bgr8(msg)
    np.testing.assert_array_equal(out[2:-2, 2:-2], flat[2:-2, 2:-2])  # interior: exact colour, right pattern
    opencv_code = {
        "rggb": cv2.COLOR_BayerBG2BGR,  # OpenCV's legacy names (cv_bridge's mapping)
        "bggr": cv2.COLOR_BayerRG2BGR,
        "gbrg": cv2.COLOR_BayerGR2BGR,
        "grbg": cv2.COLOR_BayerGB2BGR,
    }[pattern]
    known = mosaic(random_pixels("bgr8", 8, 10, seed=3), pattern)
    known_msg = msg_adapters.numpy_to_image(known, f"bayer_{pattern}8", image_type)
    np.testing.assert_array_equal(msg_adapters.image_to_bgr8(known_msg), cv2.cvtColor(known, opencv_code))
    gray_code = {"rggb": cv2.COLOR_BayerBG2GRAY, "bggr": cv2.COLOR_BayerRG2GRAY, "gbrg": cv2.COLOR_BayerGR2GRAY, "grbg": cv2.COLOR_BayerGB2GRAY}
    np.testing.assert_array_equal(msg_adapters.image_to_mono8(known_msg), cv2.cvtColor(known, gray_code[pattern]))


@pytest.mark.parametrize(
    ("encoding", "y_channel", "code"),
    [
        ("yuv422", 1, cv2.COLOR_YUV2BGR_UYVY),
        ("uyvy", 1, cv2.COLOR_YUV2BGR_UYVY),
        ("yuv422_yuy2", 0, cv2.COLOR_YUV2BGR_YUYV),
        ("yuyv", 0, cv2.COLOR_YUV2BGR_YUYV),
    ],
)
def test_yuv422(image_type: Any, encoding: str, y_channel: int, code: int) -> None:
    # Gray with alternating luma: U = V = 128, Y = 40 on even and 200 on odd columns.
    pixels = np.full((2, 6, 2), 128, dtype=np.uint8)
    pixels[:, 0::2, y_channel] = 40
    pixels[:, 1::2, y_channel] = 200
    msg = msg_adapters.numpy_to_image(pixels, encoding, image_type)
    bgr = msg_adapters.image_to_bgr8(msg)
    assert np.all(bgr[:, 0::2] < 40) and np.all(bgr[:, 1::2] > 200)  # limited-range luma, no colour cast
    assert np.all(np.ptp(bgr.astype(int), axis=2) <= 1)
    np.testing.assert_array_equal(msg_adapters.image_to_mono8(msg), pixels[:, :, y_channel])
    known = random_pixels(encoding, 4, 8, seed=5)
    known_msg = msg_adapters.numpy_to_image(known, encoding, image_type)
    np.testing.assert_array_equal(msg_adapters.image_to_bgr8(known_msg), cv2.cvtColor(known, code))


# --- errors --------------------------------------------------------------------------------------------------


def test_unsupported_encoding_lists_supported() -> None:
    msg = raw_message("32FC1", 1, 1, 4, b"\0" * 4)
    with pytest.raises(UnsupportedEncodingError, match="'32FC1'.*mono8.*yuyv"):
        msg_adapters.image_to_numpy(msg)
    with pytest.raises(UnsupportedEncodingError):
        msg_adapters.numpy_to_image(np.zeros((1, 1), np.uint8), "jpeg", ROSBAGS_IMAGE)


@pytest.mark.parametrize(
    ("height", "width", "step", "size", "match"),
    [
        (2, 3, 9, 17, r"18 \(?|fewer than step\*height = 9\*2"),
        (2, 3, 8, 100, r"step=8 < width\*bytes_per_pixel = 3\*3"),
        (0, 3, 9, 0, r"zero size: width=3, height=0"),
        (2, 0, 9, 18, r"zero size: width=0, height=2"),
    ],
)
def test_layout_errors_name_fields(height: int, width: int, step: int, size: int, match: str) -> None:
    with pytest.raises(ImageLayoutError, match=match):
        msg_adapters.image_to_numpy(raw_message("rgb8", height, width, step, bytes(size)))


def test_yuv_needs_even_width() -> None:
    with pytest.raises(ImageLayoutError, match="even width"):
        msg_adapters.image_to_numpy(raw_message("uyvy", 1, 3, 6, bytes(6)))
    with pytest.raises(ImageLayoutError, match="even width"):
        msg_adapters.numpy_to_image(np.zeros((1, 3, 2), np.uint8), "yuyv", ROSBAGS_IMAGE)


@pytest.mark.parametrize(
    ("array", "encoding", "match"),
    [
        (np.zeros((2, 2), np.uint16), "mono8", "needs a uint8 array"),
        (np.zeros((2, 2), np.uint8), "mono16", "needs a uint16 array"),
        (np.zeros((2, 2, 3), np.uint8), "mono8", r"shape \(H, W\)"),
        (np.zeros((2, 2), np.uint8), "rgb8", r"shape \(H, W, 3\)"),
        (np.zeros((0, 2, 3), np.uint8), "rgb8", "zero size"),
        (np.zeros((2, 2), np.float32), "mono8", "needs a uint8"),
    ],
)
def test_numpy_to_image_checks_the_array(array: Any, encoding: str, match: str) -> None:
    with pytest.raises(ImageLayoutError, match=match):
        msg_adapters.numpy_to_image(array, encoding, ROSBAGS_IMAGE)


def test_numpy_to_image_rejects_small_step_and_header_with_stamp() -> None:
    with pytest.raises(ImageLayoutError, match="step=5"):
        msg_adapters.numpy_to_image(np.zeros((2, 2, 3), np.uint8), "rgb8", ROSBAGS_IMAGE, step=5)
    header = ROSBAGS_HEADER(stamp=ROSBAGS_TIME(sec=1, nanosec=2), frame_id="x")
    with pytest.raises(MessageFieldError, match="either header or stamp_ns"):
        msg_adapters.numpy_to_image(np.zeros((2, 2), np.uint8), "mono8", ROSBAGS_IMAGE, header=header, stamp_ns=3)
    msg = msg_adapters.numpy_to_image(np.zeros((2, 2), np.uint8), "mono8", ROSBAGS_IMAGE, header=header)
    assert msg.header is header


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("data", [1, 256], r"\[0, 255\]"),
        ("data", [1.5] * 4, r"\[0, 255\]"),
        ("data", None, "Image.data must be"),
        ("data", np.zeros(4, np.float32), "1-D uint8"),
        ("data", array.array("H", [0, 0]), "contiguous byte buffer"),
        ("width", -1, r"'width' = -1"),
        ("width", "2", "'width' must be an integer"),
        ("step", 2.0, "'step' must be an integer"),
        ("encoding", None, "unsupported Image.encoding None"),
    ],
)
def test_malformed_fields(field: str, value: Any, match: str) -> None:
    fields: dict[str, Any] = {"height": 2, "width": 2, "encoding": "mono8", "is_bigendian": 0, "step": 2, "data": bytes(4)}
    fields[field] = value
    with pytest.raises(MsgAdapterError, match=match):
        msg_adapters.image_to_numpy(SimpleNamespace(**fields))


def test_missing_field() -> None:
    with pytest.raises(MessageFieldError, match="no field 'step'"):
        msg_adapters.image_to_numpy(SimpleNamespace(height=1, width=1, encoding="mono8", is_bigendian=0, data=b"\0"))


def test_tiny_bayer_is_an_error_not_an_opencv_exception() -> None:
    msg = raw_message("bayer_rggb8", 1, 3, 3, bytes(3))
    with pytest.raises(ImageLayoutError, match="Bayer"):
        msg_adapters.image_to_bgr8(msg)


# --- property-based: random and malformed messages ---------------------------------------------------------

CONTAINERS = ("bytes", "array", "list", "ndarray")


def make_data(raw: bytes, container: str) -> Any:
    if container == "bytes":
        return raw
    if container == "array":
        return array.array("B", raw)
    if container == "list":
        return list(raw)
    return np.frombuffer(raw, dtype=np.uint8).copy()


@st.composite
def image_fields(draw: st.DrawFn) -> dict[str, Any]:
    encoding = draw(st.sampled_from([*ALL_ENCODINGS, "32FC1", "", "RGB8"]))
    bpp = msg_adapters.ENCODINGS[encoding].bytes_per_pixel if encoding in msg_adapters.ENCODINGS else 4
    height = draw(st.integers(0, 4))
    width = draw(st.integers(0, 5))
    step = max(0, width * bpp + draw(st.integers(-2, 3)))
    size = max(0, step * height + draw(st.integers(-3, 2)))
    raw = draw(st.binary(min_size=size, max_size=size))
    return {
        "encoding": encoding,
        "height": height,
        "width": width,
        "step": step,
        "is_bigendian": draw(st.integers(0, 1)),
        "data": make_data(raw, draw(st.sampled_from(CONTAINERS))),
    }


def check_outcome(msg: Any, fields: dict[str, Any]) -> None:
    """Every helper returns the right array or raises the package's own error, nothing else."""
    try:
        pixels = msg_adapters.image_to_numpy(msg)
    except MsgAdapterError:
        info = msg_adapters.ENCODINGS.get(fields["encoding"])
        valid = (
            info is not None
            and fields["height"] > 0
            and fields["width"] > 0
            and fields["step"] >= fields["width"] * info.bytes_per_pixel
            and len(fields["data"]) >= fields["step"] * fields["height"]
            and not (info.channels == 2 and fields["width"] % 2)
        )
        assert not valid, f"valid message rejected: {fields}"
        return
    expected = reference_decode(
        fields["encoding"], fields["height"], fields["width"], fields["step"], bytes(bytearray(fields["data"])),
        bool(fields["is_bigendian"]),
    )
    np.testing.assert_array_equal(pixels, expected)
    h, w = fields["height"], fields["width"]
    gray_shaped = fields["encoding"] in ("mono8", "8UC1", "mono16", "16UC1")
    helpers = ((msg_adapters.image_to_bgr8, (h, w, 3)), (msg_adapters.image_to_mono8, (h, w)),
               (msg_adapters.image_to_mono8_or_bgr8, (h, w) if gray_shaped else (h, w, 3)))
    for helper, shape in helpers:
        try:
            out = helper(msg)
        except MsgAdapterError:
            assert fields["encoding"].startswith("bayer") and min(h, w) < 2
            continue
        assert out.shape == shape and out.dtype == np.uint8


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(image_fields())
def test_random_messages_rosbags_or_plain(fields: dict[str, Any]) -> None:
    check_outcome(raw_message(**{k: fields[k] for k in ("encoding", "height", "width", "step", "data")}, bigendian=fields["is_bigendian"]), fields)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(image_fields())
def test_random_messages_rclpy(fields: dict[str, Any]) -> None:
    msg = make_msg(RclpyImage, **fields)
    check_outcome(msg, fields)


@settings(max_examples=100, deadline=None)
@given(
    st.fixed_dictionaries(
        {},
        optional={
            "height": st.one_of(st.integers(-3, 3), st.none(), st.text(max_size=2), st.floats(), st.booleans()),
            "width": st.one_of(st.integers(-3, 3), st.none(), st.floats()),
            "step": st.one_of(st.integers(-3, 12), st.none(), st.floats()),
            "encoding": st.one_of(st.sampled_from(ALL_ENCODINGS), st.none(), st.integers(), st.text(max_size=4)),
            "is_bigendian": st.one_of(st.integers(-2, 300), st.none(), st.booleans(), st.text(max_size=2)),
            "data": st.one_of(
                st.binary(max_size=20),
                st.lists(st.integers(-300, 300), max_size=20),
                st.lists(st.floats(), max_size=4),
                st.text(max_size=5),
                st.none(),
                st.integers(),
            ),
        },
    )
)
def test_malformed_messages_only_raise_msg_adapter_error(fields: dict[str, Any]) -> None:
    msg = SimpleNamespace(**fields)
    for helper in (msg_adapters.image_to_numpy, msg_adapters.image_to_bgr8, msg_adapters.image_to_mono8,
                   msg_adapters.image_to_mono8_or_bgr8):
        try:
            out = helper(msg)
        except MsgAdapterError:
            continue
        assert isinstance(out, np.ndarray) and out.shape[:2] == (fields["height"], fields["width"])
