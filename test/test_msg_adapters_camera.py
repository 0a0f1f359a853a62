"""msg_adapters.camera: CameraInfo -> CameraModel (binning, ROI, K vs P), undistortion and rectification."""
from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import CameraInfo as RclpyCameraInfo
from sensor_msgs.msg import RegionOfInterest as RclpyRoi

import msg_adapters
from msg_adapters import CameraModel
from msg_adapters.errors import CameraInfoError, ImageLayoutError, MsgAdapterError

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T = TYPESTORE.types
K_PLUMB = [458.654, 0.0, 367.215, 0.0, 457.296, 248.375, 0.0, 0.0, 1.0]  # EuRoC cam0
D_PLUMB = [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0]
K_FISHEYE = [284.9, 0.0, 421.6, 0.0, 285.2, 398.5, 0.0, 0.0, 1.0]  # T265-like
D_FISHEYE = [-0.0045, 0.0402, -0.0382, 0.0066]
IDENTITY = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]


def p_from_k(k: list[float]) -> list[float]:
    return [k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, 0.0, 0.0, 1.0, 0.0]


def camera_info(flavor: str, **fields: Any) -> Any:
    """A CameraInfo of ``flavor`` ('rclpy' or 'rosbags'): 752x480 plumb_bob unless overridden; roi=(x, y, w, h)."""
    values: dict[str, Any] = {
        "width": 752,
        "height": 480,
        "distortion_model": "plumb_bob",
        "d": D_PLUMB,
        "k": K_PLUMB,
        "r": IDENTITY,
        "p": p_from_k(K_PLUMB),
        "binning_x": 0,
        "binning_y": 0,
        "roi": (0, 0, 0, 0),
    }
    values.update(fields)
    x, y, w, h = values.pop("roi")
    if flavor == "rclpy":
        roi = RclpyRoi(x_offset=x, y_offset=y, width=w, height=h)
        return RclpyCameraInfo(roi=roi, **{k: v for k, v in values.items()})
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=x, y_offset=y, height=h, width=w, do_rectify=False)
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="cam")
    arrays = {k: np.asarray(values.pop(k), dtype=np.float64) for k in ("d", "k", "r", "p")}
    return T["sensor_msgs/msg/CameraInfo"](header=header, roi=roi, **values, **arrays)


@pytest.fixture(params=["rclpy", "rosbags"])
def flavor(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def pinhole(points: np.ndarray[Any, Any], p3: np.ndarray[Any, Any], r: np.ndarray[Any, Any] | None = None) -> np.ndarray[Any, Any]:
    """Ideal pixel positions of camera-frame 3D points through the rotation ``r`` and intrinsics ``p3``."""
    rotated = points @ (np.eye(3) if r is None else r).T
    uvw = rotated @ p3.T
    return uvw[:, :2] / uvw[:, 2:]


def grid_points(k: np.ndarray[Any, Any], width: int, height: int, margin: float) -> np.ndarray[Any, Any]:
    """3D points (z = 2 m) whose ideal projections cover the image minus ``margin`` px."""
    u, v = np.meshgrid(np.linspace(margin, width - margin, 9), np.linspace(margin, height - margin, 7))
    rays = np.linalg.inv(k) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    return (2.0 * rays).T


# --- construction ------------------------------------------------------------------------------------------


def test_plain_camera_info(flavor: str) -> None:
    model = CameraModel.from_camera_info(camera_info(flavor))
    assert (model.width, model.height, model.binning_x, model.binning_y) == (752, 480, 1, 1)
    assert model.roi == (0, 0, 752, 480)
    np.testing.assert_array_equal(model.K, np.reshape(K_PLUMB, (3, 3)))
    np.testing.assert_array_equal(model.D, D_PLUMB)
    np.testing.assert_array_equal(model.P, np.reshape(p_from_k(K_PLUMB), (3, 4)))
    assert model.distortion_model == "plumb_bob" and model.is_distorted and model.needs_rectification
    assert not model.K.flags.writeable
    with pytest.raises(AttributeError):
        model.width = 3  # type: ignore[misc]


def test_binning_and_roi_as_image_geometry(flavor: str) -> None:
    k = [400.0, 0.0, 320.0, 0.0, 410.0, 240.0, 0.0, 0.0, 1.0]
    p = [390.0, 0.0, 330.0, -39.0, 0.0, 395.0, 245.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    model = CameraModel.from_camera_info(
        camera_info(flavor, width=640, height=480, k=k, p=p, binning_x=2, binning_y=4, roi=(100, 40, 400, 320))
    )
    assert (model.width, model.height) == (200, 80)
    # image_geometry: c -= offset, then row scaled by 1/binning (fx, cx, Tx for x; fy, cy for y).
    np.testing.assert_allclose(model.K, [[200.0, 0.0, 110.0], [0.0, 102.5, 50.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(model.P, [[195.0, 0.0, 115.0, -19.5], [0.0, 98.75, 51.25, 0.0], [0.0, 0.0, 1.0, 0.0]])
    assert model.rectified_intrinsics == msg_adapters.PinholeIntrinsics(195.0, 98.75, 115.0, 51.25, 200, 80)


def test_roi_maps_are_the_cropped_full_maps(flavor: str) -> None:
    full = CameraModel.from_camera_info(camera_info(flavor, binning_x=2, binning_y=2))
    reduced = CameraModel.from_camera_info(camera_info(flavor, binning_x=2, binning_y=2, roi=(100, 60, 400, 300)))
    full_x, full_y = cv2.convertMaps(*full.rectification_maps, cv2.CV_32FC1)
    red_x, red_y = cv2.convertMaps(*reduced.rectification_maps, cv2.CV_32FC1)
    x0, y0 = 50, 30  # ROI offset in binned pixels
    np.testing.assert_allclose(red_x, full_x[y0 : y0 + 150, x0 : x0 + 200] - x0, atol=1.0 / 16)
    np.testing.assert_allclose(red_y, full_y[y0 : y0 + 150, x0 : x0 + 200] - y0, atol=1.0 / 16)


def test_zero_r_and_p_fall_back_to_identity_and_k(flavor: str) -> None:
    model = CameraModel.from_camera_info(camera_info(flavor, r=[0.0] * 9, p=[0.0] * 12))
    np.testing.assert_array_equal(model.R, np.eye(3))
    np.testing.assert_array_equal(model.P[:, :3], model.K)


@pytest.mark.parametrize(("model_name", "d"), [("", []), ("none", []), ("", [0.0] * 5), ("plumb_bob", [0.0] * 5)])
def test_no_distortion(flavor: str, model_name: str, d: list[float]) -> None:
    model = CameraModel.from_camera_info(camera_info(flavor, distortion_model=model_name, d=d))
    assert not model.is_distorted and not model.needs_rectification
    image = np.arange(752 * 480, dtype=np.uint32).astype(np.uint8).reshape(480, 752)
    assert model.rectify_image(image) is image


@pytest.mark.parametrize(
    "d",
    [
        [-0.3, 0.1, 1e-4, -2e-4, 0.0, 0.05, -0.02, 0.01],
        [-0.3, 0.1, 1e-4, -2e-4, 0.0, 0.05, -0.02, 0.01, 1e-3, -1e-3, 5e-4, 2e-4],  # + thin prism
        [-0.3, 0.1, 1e-4, -2e-4, 0.0, 0.05, -0.02, 0.01, 1e-3, -1e-3, 5e-4, 2e-4, 0.01, -0.02],  # + tilt (depthai-ros)
    ],
    ids=["8", "12", "14"],
)
def test_rational_polynomial(flavor: str, d: list[float]) -> None:
    model = CameraModel.from_camera_info(camera_info(flavor, distortion_model="rational_polynomial", d=d))
    k = model.K
    points = grid_points(k, 752, 480, margin=40.0)
    distorted, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), k, np.asarray(d))
    np.testing.assert_allclose(model.undistort_points(distorted.reshape(-1, 2)), pinhole(points, k), atol=0.05)


# --- K vs P --------------------------------------------------------------------------------------------------


def test_rectified_topics_use_p_raw_topics_are_rectified_to_p(flavor: str) -> None:
    k = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
    p = [450.0, 0.0, 300.0, 0.0, 0.0, 455.0, 250.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    model = CameraModel.from_camera_info(camera_info(flavor, width=640, height=480, k=k, p=p, distortion_model="", d=[]))
    assert model.rectified_intrinsics == msg_adapters.PinholeIntrinsics(450.0, 455.0, 300.0, 250.0, 640, 480)
    assert model.raw_intrinsics == msg_adapters.PinholeIntrinsics(500.0, 500.0, 320.0, 240.0, 640, 480)
    assert model.needs_rectification  # no distortion, but K != P: raw images are remapped to P
    points = grid_points(np.reshape(k, (3, 3)), 640, 480, margin=10.0)
    raw_px = pinhole(points, np.reshape(k, (3, 3)))
    np.testing.assert_allclose(model.undistort_points(raw_px), pinhole(points, model.P[:, :3]), atol=1e-6)
    assert msg_adapters.is_rectified_topic("/cam/image_rect")
    assert msg_adapters.is_rectified_topic("/cam/image_rect_color/")
    assert not msg_adapters.is_rectified_topic("/cam/image_raw")
    assert msg_adapters.is_rectified_topic("/cam/image_rect/compressed")  # judged by its image_transport base


# --- undistortion with exact numbers ---------------------------------------------------------------------


def test_plumb_bob_points_land_on_pinhole_positions(flavor: str) -> None:
    model = CameraModel.from_camera_info(camera_info(flavor))
    k = model.K
    points = grid_points(k, 752, 480, margin=30.0)
    distorted, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), k, model.D)
    undistorted = model.undistort_points(distorted.reshape(-1, 2))
    assert np.max(np.abs(undistorted - pinhole(points, k))) < 0.05


def test_plumb_bob_with_four_coefficients_equals_five_with_zero_k3(flavor: str) -> None:
    four = CameraModel.from_camera_info(camera_info(flavor, d=D_PLUMB[:4]))
    five = CameraModel.from_camera_info(camera_info(flavor, d=[*D_PLUMB[:4], 0.0]))
    for a, b in zip(four.rectification_maps, five.rectification_maps):
        np.testing.assert_array_equal(a, b)


def test_plumb_bob_with_rotation_and_new_p(flavor: str) -> None:
    r = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0]
    p = [430.0, 0.0, 360.0, 0.0, 0.0, 430.0, 250.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    model = CameraModel.from_camera_info(camera_info(flavor, r=r.ravel().tolist(), p=p))
    points = grid_points(model.K, 752, 480, margin=40.0)
    distorted, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), model.K, model.D)
    expected = pinhole(points, model.P[:, :3], r)
    assert np.max(np.abs(model.undistort_points(distorted.reshape(-1, 2)) - expected)) < 0.05


def test_equidistant_points_land_on_pinhole_positions(flavor: str) -> None:
    info = camera_info(
        flavor, width=848, height=800, distortion_model="equidistant", d=D_FISHEYE, k=K_FISHEYE, p=p_from_k(K_FISHEYE)
    )
    model = CameraModel.from_camera_info(info)
    k = model.K
    points = grid_points(k, 848, 800, margin=150.0)
    distorted, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, model.D)
    undistorted = model.undistort_points(distorted.reshape(-1, 2))
    assert np.max(np.abs(undistorted - pinhole(points, k))) < 0.05


@pytest.mark.parametrize("distortion", ["plumb_bob", "equidistant"])
def test_rectification_maps_point_at_the_distorted_positions(flavor: str, distortion: str) -> None:
    if distortion == "plumb_bob":
        info, width, height = camera_info(flavor), 752, 480
    else:
        info = camera_info(
            flavor, width=848, height=800, distortion_model="equidistant", d=D_FISHEYE, k=K_FISHEYE, p=p_from_k(K_FISHEYE)
        )
        width, height = 848, 800
    model = CameraModel.from_camera_info(info)
    assert model.rectification_maps is model.rectification_maps  # built once, cached
    map_x, map_y = cv2.convertMaps(*model.rectification_maps, cv2.CV_32FC1)
    u, v = np.meshgrid(np.arange(60, width - 60, 37), np.arange(60, height - 60, 29))
    rays = (np.linalg.inv(model.P[:, :3]) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])).T
    if distortion == "plumb_bob":
        raw, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), model.K, model.D)
    else:
        raw, _ = cv2.fisheye.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), model.K, model.D)
    sampled = np.stack([map_x[v.ravel(), u.ravel()], map_y[v.ravel(), u.ravel()]], axis=1)
    np.testing.assert_allclose(sampled, raw.reshape(-1, 2), atol=0.05)


def test_rectify_image_moves_a_blob_to_its_pinhole_position(flavor: str) -> None:
    model = CameraModel.from_camera_info(camera_info(flavor))
    point = np.array([[-0.6, -0.4, 1.0]])  # near the top-left corner, where distortion is large
    raw_xy = cv2.projectPoints(point, np.zeros(3), np.zeros(3), model.K, model.D)[0].reshape(2)
    ideal_xy = pinhole(point, model.K)[0]
    assert np.linalg.norm(raw_xy - ideal_xy) > 20.0
    yy, xx = np.mgrid[0:480, 0:752]
    blob = np.exp(-((xx - raw_xy[0]) ** 2 + (yy - raw_xy[1]) ** 2) / (2 * 3.0**2))
    raw = np.stack([blob] * 3, axis=2).astype(np.float32)
    rectified = model.rectify_image(raw)
    assert rectified.shape == raw.shape
    peak = np.unravel_index(np.argmax(rectified[:, :, 0]), (480, 752))
    assert abs(peak[1] - ideal_xy[0]) <= 1.5 and abs(peak[0] - ideal_xy[1]) <= 1.5
    with pytest.raises(ImageLayoutError, match=r"\(height, width\) = \(480, 752\)"):
        model.rectify_image(np.zeros((480, 751), np.uint8))


# --- from_intrinsics -----------------------------------------------------------------------------------------


def test_from_intrinsics() -> None:
    model = CameraModel.from_intrinsics(320.0, 321.0, 319.5, 239.5, 640, 480)
    assert model.rectified_intrinsics == msg_adapters.PinholeIntrinsics(320.0, 321.0, 319.5, 239.5, 640, 480)
    assert model.raw_intrinsics == model.rectified_intrinsics
    assert not model.needs_rectification
    np.testing.assert_array_equal(model.rectified_intrinsics.K, model.K)
    np.testing.assert_allclose(model.undistort_points([[10.0, 20.0]]), [[10.0, 20.0]])


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((0.0, 1.0, 1.0, 1.0, 10, 10), "focal lengths must be finite and > 0, got fx=0.0"),
        ((1.0, float("nan"), 1.0, 1.0, 10, 10), "fy=nan"),
        ((1.0, 1.0, float("inf"), 1.0, 10, 10), "principal point"),
        ((1.0, 1.0, 1.0, 1.0, 0, 10), "width must be a positive integer"),
        ((1.0, 1.0, 1.0, 1.0, 10, 2.5), "height must be a positive integer"),
    ],
)
def test_from_intrinsics_errors(args: tuple[Any, ...], match: str) -> None:
    with pytest.raises(CameraInfoError, match=match):
        CameraModel.from_intrinsics(*args)


# --- errors --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        ({"k": [0.0] * 9}, "all zero: the camera is uncalibrated"),
        ({"k": [-1.0, 0, 1, 0, 1, 1, 0, 0, 1]}, r"k focal lengths .* fx=-1.0"),
        ({"k": [float("nan"), 0, 1, 0, 1, 1, 0, 0, 1]}, "k must be finite"),
        ({"p": [1e300, 0, 1, 0, 0, 1, 1, 0, 0, 0, 1, 0]}, r"p focal lengths must be within \[0.001, 1e\+07\] px"),
        ({"k": [1e-300, 0, 1, 0, 1e-300, 1, 0, 0, 1]}, r"k focal lengths must be within"),
        ({"p": [400.0, 0, 1e300, 0, 0, 400.0, 1, 0, 0, 0, 1, 0]}, r"p principal point must be within 1e\+07 px"),
        ({"k": [1.0, 0, 1, 0, 1, 1, 0, 0, 2]}, r"k last row must be \[0, 0, 1\]"),
        ({"p": [1.0, 0, 1, 0, 0, 0.0, 1, 0, 0, 0, 1, 0]}, r"p focal lengths .* fy=0.0"),
        ({"distortion_model": "kannala_brandt"}, r"unknown .*'kannala_brandt'; supported: plumb_bob, rational_polynomial, equidistant, none"),
        ({"d": [0.1, 0.2, 0.0]}, "'plumb_bob' needs 4 or 5 coefficients in d, got 3"),
        ({"distortion_model": "rational_polynomial"}, "'rational_polynomial' needs 8 or 12 or 14 coefficients in d, got 5"),
        ({"distortion_model": "equidistant"}, "'equidistant' needs 4 coefficients in d, got 5"),
        ({"distortion_model": "", "d": [0.1]}, "is '' but d is nonzero"),
        ({"d": [0.1, float("inf"), 0, 0, 0]}, "d must be finite"),
        ({"r": [2.0, 0, 0, 0, 1, 0, 0, 0, 1]}, "r must be a rotation matrix"),
        ({"width": 0}, "zero size: width=0"),
        ({"roi": (700, 0, 100, 100)}, "outside the 752x480 image"),
        ({"roi": (0, 0, 0, 100)}, "is empty"),
        ({"roi": (0, 0, 3, 3), "binning_x": 4}, "leaves an empty image"),
    ],
)
def test_camera_info_errors(flavor: str, fields: dict[str, Any], match: str) -> None:
    with pytest.raises(CameraInfoError, match=match):
        CameraModel.from_camera_info(camera_info(flavor, **fields))


def test_camera_info_size_is_bounded_by_the_compressed_image_pixel_bound(flavor: str) -> None:
    """A CameraInfo claiming more than MAX_DECODED_PIXELS is refused before any map is built; the bound is accepted."""
    from msg_adapters.compressed import MAX_DECODED_PIXELS

    side = 8192  # 8192 x 8192 = 64 Mpx, exactly the bound
    assert side * side == MAX_DECODED_PIXELS
    model = CameraModel.from_camera_info(camera_info(flavor, width=side, height=side))
    assert (model.width, model.height) == (side, side)
    with pytest.raises(CameraInfoError, match=rf"size 8192x8193 \(after ROI and binning\) is more than {MAX_DECODED_PIXELS}"):
        CameraModel.from_camera_info(camera_info(flavor, width=side, height=side + 1))
    with pytest.raises(CameraInfoError, match="size 10000000x10000000 .* is more than"):
        msg_adapters.usable_camera_model(camera_info(flavor, width=10_000_000, height=10_000_000), rectified=False)
    # the bound is on the published images (the maps' size): a larger sensor binned or cropped below it is fine
    binned = CameraModel.from_camera_info(camera_info(flavor, width=2 * side, height=2 * side, binning_x=2, binning_y=2))
    assert (binned.width, binned.height) == (side, side)
    cropped = CameraModel.from_camera_info(camera_info(flavor, width=2 * side, height=side, roi=(0, 0, side, side)))
    assert (cropped.width, cropped.height) == (side, side)


@pytest.mark.parametrize("distortion_model", ["plumb_bob", "rational_polynomial", "equidistant"])
def test_known_distortion_model_with_empty_d_is_no_distortion(flavor: str, distortion_model: str) -> None:
    """Drivers that publish ``plumb_bob`` with an empty D mean no distortion (image_geometry reads it so)."""
    model = CameraModel.from_camera_info(camera_info(flavor, distortion_model=distortion_model, d=[]))
    assert model.distortion_model == "none" and model.D.size == 0 and not model.is_distorted


def test_wrong_length_k_and_missing_fields() -> None:
    base = {name: getattr(camera_info("rosbags"), name) for name in ("width", "height", "distortion_model", "d", "r", "p", "binning_x", "binning_y", "roi")}
    with pytest.raises(MsgAdapterError, match="'k' must have 9 elements, got 4"):
        CameraModel.from_camera_info(SimpleNamespace(k=[1.0] * 4, **base))
    with pytest.raises(MsgAdapterError, match="no field 'k'"):
        CameraModel.from_camera_info(SimpleNamespace(**base))


def test_ros1_upper_case_fields() -> None:
    info = camera_info("rosbags")
    ros1 = SimpleNamespace(
        width=752, height=480, distortion_model="plumb_bob", D=info.d, K=info.k, R=info.r, P=info.p,
        binning_x=0, binning_y=0, roi=info.roi,
    )
    np.testing.assert_array_equal(CameraModel.from_camera_info(ros1).K, np.reshape(K_PLUMB, (3, 3)))


def test_undistort_points_checks_shape() -> None:
    model = CameraModel.from_camera_info(camera_info("rosbags"))
    with pytest.raises(ImageLayoutError, match=r"shape \(N, 2\)"):
        model.undistort_points(np.zeros((3, 3)))
    assert model.undistort_points(np.zeros((0, 2))).shape == (0, 2)


# --- property-based ------------------------------------------------------------------------------------------

number = st.one_of(st.floats(-1e3, 1e3), st.sampled_from([0.0, float("nan"), float("inf"), 1.0]))


@settings(max_examples=120, deadline=None)
@given(
    k=st.one_of(st.just(K_PLUMB), st.just(K_FISHEYE), st.lists(number, min_size=7, max_size=10)),
    fx=st.one_of(st.floats(1.0, 1e3), number),
    model_name=st.sampled_from(["plumb_bob", "rational_polynomial", "equidistant", "", "none", "fisheye", 3]),
    d=st.one_of(st.none(), st.lists(st.floats(-1, 1), max_size=9)),
    r=st.sampled_from([IDENTITY, [0.0] * 9, [1.0] * 9]),
    p_zero=st.booleans(),
    size=st.tuples(st.integers(-2, 60), st.integers(0, 60)),
    binning=st.tuples(st.integers(0, 5), st.integers(-1, 5)),
    roi=st.one_of(st.just((0, 0, 0, 0)), st.tuples(*[st.integers(0, 60)] * 4)),
)
def test_random_camera_info_gives_a_model_or_our_error(
    k: list[float], fx: float, model_name: Any, d: list[float], r: list[float], p_zero: bool,
    size: tuple[int, int], binning: tuple[int, int], roi: tuple[int, int, int, int],
) -> None:
    k = [fx, *k[1:]]
    if d is None:  # the right number of coefficients for the model
        d = {"plumb_bob": D_PLUMB, "rational_polynomial": [0.01] * 8, "equidistant": D_FISHEYE}.get(str(model_name), [])
    msg = SimpleNamespace(
        width=size[0], height=size[1], distortion_model=model_name, d=d, k=k, r=r,
        p=[0.0] * 12 if p_zero or len(k) != 9 else [*k[:3], 0.0, *k[3:6], 0.0, *k[6:], 0.0],
        binning_x=binning[0], binning_y=binning[1],
        roi=SimpleNamespace(x_offset=roi[0], y_offset=roi[1], width=roi[2], height=roi[3]),
    )
    try:
        model = CameraModel.from_camera_info(msg)
    except MsgAdapterError:
        event("rejected")
        return
    event("accepted")
    assert model.width > 0 and model.height > 0
    assert model.K[0, 0] > 0 and model.K[1, 1] > 0 and np.all(np.isfinite(model.P))
    assert model.undistort_points([[1.0, 1.0]]).shape == (1, 2)


def test_rectified_coverage_is_the_fraction_of_the_rectified_image_that_maps_into_the_raw_image():
    import dataclasses

    model = CameraModel.from_intrinsics(458.654, 457.296, 367.215, 248.375, 752, 480)  # EuRoC cam0
    assert model.rectified_coverage() == 1.0  # nothing to remap
    euroc = dataclasses.replace(model, D=np.array([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0]),
                                distortion_model="plumb_bob")
    assert euroc.rectified_coverage() > 0.99  # barrel distortion, P = K: the rectified image lies inside the raw one
    shifted = dataclasses.replace(model, P=np.array([[458.654, 0.0, 367.215 + 376.0, 0.0], [0.0, 457.296, 248.375, 0.0],
                                                      [0.0, 0.0, 1.0, 0.0]]))  # principal point moved by half the width
    assert shifted.rectified_coverage() == pytest.approx(0.5, abs=0.01)
    absurd = dataclasses.replace(model, D=np.array([1e30, 0.0, 0.0, 0.0, 0.0]), distortion_model="plumb_bob")
    assert absurd.rectified_coverage() < 0.01


def test_check_rectified_coverage_refuses_a_calibration_that_maps_the_image_outside_itself(flavor: str) -> None:
    msg_adapters.check_rectified_coverage(CameraModel.from_camera_info(camera_info(flavor)))  # EuRoC cam0: passes
    absurd = CameraModel.from_camera_info(camera_info(flavor, d=[1e30, 0.0, 0.0, 0.0, 0.0]))
    with pytest.raises(CameraInfoError, match=r"keeps only 0\.\d % of each image .*\(D=\[1e\+30"):
        msg_adapters.check_rectified_coverage(absurd)
    shifted = CameraModel.from_camera_info(camera_info(flavor, d=[0.0] * 5, p=p_from_k([458.654, 0.0, 367.215 + 376.0, 0.0,
                                                                                        457.296, 248.375, 0.0, 0.0, 1.0])))
    msg_adapters.check_rectified_coverage(shifted)  # half the image: usable
    with pytest.raises(CameraInfoError, match="keeps only 5"):
        msg_adapters.check_rectified_coverage(shifted, minimum=0.6)


def test_camera_info_key_is_the_content_of_either_message_flavour_and_ros1_field_names(flavor: str) -> None:
    key = msg_adapters.camera_info_key(camera_info(flavor))
    assert key == msg_adapters.camera_info_key(camera_info(flavor))
    assert key == msg_adapters.camera_info_key(camera_info("rosbags" if flavor == "rclpy" else "rclpy"))
    assert hash(key) == hash(msg_adapters.camera_info_key(camera_info(flavor)))
    for change in ({"d": [0.0] * 5}, {"p": p_from_k([458.0, 0.0, 367.215, 0.0, 457.296, 248.375, 0.0, 0.0, 1.0])},
                   {"roi": (0, 0, 376, 240)}, {"binning_x": 2}, {"distortion_model": "rational_polynomial"}):
        assert msg_adapters.camera_info_key(camera_info(flavor, **change)) != key, change
    nan = msg_adapters.camera_info_key(camera_info(flavor, d=[float("nan")] * 5))
    assert nan == msg_adapters.camera_info_key(camera_info(flavor, d=[float("nan")] * 5))  # NaNs compare as bytes
    roi = SimpleNamespace(x_offset=0, y_offset=0, width=0, height=0, do_rectify=False)
    ros1 = SimpleNamespace(width=752, height=480, distortion_model="plumb_bob", D=D_PLUMB, K=K_PLUMB, R=IDENTITY,
                           P=p_from_k(K_PLUMB), binning_x=0, binning_y=0, roi=roi)
    assert msg_adapters.camera_info_key(ros1) == key
    with pytest.raises(MsgAdapterError, match="no field 'roi'"):
        msg_adapters.camera_info_key(SimpleNamespace(width=752))


def test_camera_info_stream_rebuilds_only_on_new_content_and_refuses_a_refused_one_again_unparsed(
    flavor: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from msg_adapters import camera as camera_module

    parsed: list[Any] = []
    real = camera_module.usable_camera_model
    monkeypatch.setattr(camera_module, "usable_camera_model", lambda msg, rectified: parsed.append(msg) or real(msg, rectified))
    stream = msg_adapters.CameraInfoStream(rectified=False)
    assert stream.update(camera_info(flavor)) and not stream.update(camera_info(flavor))
    first = stream.model
    absurd = camera_info(flavor, d=[1e30, 0.0, 0.0, 0.0, 0.0])
    for _ in range(2):
        with pytest.raises(CameraInfoError, match="keeps only 0.0 % of each image"):
            stream.update(absurd)
    assert stream.model is first and len(parsed) == 2  # the repeats were neither parsed nor rebuilt
    assert msg_adapters.CameraInfoStream(rectified=True).update(absurd)  # rectified images: D is never applied
