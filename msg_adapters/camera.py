"""``sensor_msgs/CameraInfo`` -> camera model (image_geometry's PinholeCameraModel semantics), with rectification.

K-vs-P rule (as image_geometry): ``K`` describes the raw, distorted image; ``P`` (left 3x3) describes the rectified
image. Images from ``image_rect*`` topics are already rectified: use :attr:`CameraModel.rectified_intrinsics` (from
``P``) and do not undistort again. Raw images go through :meth:`CameraModel.rectify_image`, whose output also has
:attr:`CameraModel.rectified_intrinsics`. So the network always sees ``P``'s intrinsics.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Optional, Tuple

import cv2
import numpy as np
import numpy.typing as npt

from msg_adapters._fields import get_field, get_float_array_field, get_int_field
from msg_adapters.compressed import MAX_DECODED_PIXELS, base_image_topic
from msg_adapters.errors import CameraInfoError, ImageLayoutError, MessageFieldError

FloatArray = npt.NDArray[np.float64]

DISTORTION_COEFFICIENTS: dict[str, tuple[int, ...]] = {
    "plumb_bob": (4, 5),
    "rational_polynomial": (8, 12, 14),
    "equidistant": (4,),
}
"""Supported ``distortion_model`` values and the numbers of ``D`` coefficients each accepts, in OpenCV's order
(plus ``""``/``"none"``: no D). ``plumb_bob``: k1 k2 p1 p2 [k3]; ``rational_polynomial``: k1 k2 p1 p2 k3 k4 k5 k6
[s1 s2 s3 s4 [tau_x tau_y]] (drivers such as depthai-ros publish all 14); ``equidistant``: k1 k2 k3 k4."""
_NO_DISTORTION = ("", "none")
_ORTHONORMAL_TOL = 1e-4
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


@dataclass(frozen=True)
class PinholeIntrinsics:
    """Pinhole intrinsics in pixels of a ``width`` x ``height`` image (optical frame: x right, y down, z forward)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def K(self) -> FloatArray:  # noqa: N802 - the standard name of the camera matrix
        """3x3 camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def is_rectified_topic(topic: str) -> bool:
    """True if the topic's last name starts with ``image_rect`` (``image_rect``, ``image_rect_color``, ...); a
    transport topic is judged by its base (``.../image_rect/compressed`` is rectified)."""
    return base_image_topic(topic).rstrip("/").rsplit("/", 1)[-1].startswith("image_rect")


def _readonly(array: FloatArray) -> FloatArray:
    """``array`` marked read-only (the model is immutable)."""
    array.setflags(write=False)
    return array


MAX_CAMERA_PARAMETER_PX = 1e7
"""Largest focal length or principal-point coordinate accepted (px): far beyond any lens, small enough that the
arithmetic on it cannot overflow."""
MIN_FOCAL_PX = 1e-3
"""Smallest focal length accepted (px)."""


def _check_focal(name: str, fx: float, fy: float, cx: float = 0.0, cy: float = 0.0) -> None:
    """Focal lengths finite and in [``MIN_FOCAL_PX``, ``MAX_CAMERA_PARAMETER_PX``], the principal point finite and
    within ``MAX_CAMERA_PARAMETER_PX``."""
    if not (math.isfinite(fx) and math.isfinite(fy) and fx > 0.0 and fy > 0.0):
        raise CameraInfoError(f"{name} focal lengths must be finite and > 0, got fx={fx}, fy={fy}")
    if not (math.isfinite(cx) and math.isfinite(cy)):
        raise CameraInfoError(f"principal point must be finite, got cx={cx}, cy={cy}")
    if not (MIN_FOCAL_PX <= fx <= MAX_CAMERA_PARAMETER_PX and MIN_FOCAL_PX <= fy <= MAX_CAMERA_PARAMETER_PX):
        raise CameraInfoError(f"{name} focal lengths must be within [{MIN_FOCAL_PX:g}, {MAX_CAMERA_PARAMETER_PX:g}] px, "
                              f"got fx={fx}, fy={fy}")
    if not (abs(cx) <= MAX_CAMERA_PARAMETER_PX and abs(cy) <= MAX_CAMERA_PARAMETER_PX):
        raise CameraInfoError(f"{name} principal point must be within {MAX_CAMERA_PARAMETER_PX:g} px, got cx={cx}, cy={cy}")


def _check_finite(name: str, values: FloatArray) -> None:
    """All of ``values`` finite, else :class:`CameraInfoError` naming ``name``."""
    if not np.all(np.isfinite(values)):
        raise CameraInfoError(f"CameraInfo.{name} must be finite, got {values.tolist()}")


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Camera of the images on a topic, with binning and ROI applied to ``K`` and ``P`` as image_geometry does.

    (image_geometry's C++ PinholeCameraModel: principal point minus the ROI offset, then rows 0/1 divided by the
    binning, Tx/Ty included; the skew term is divided too, which image_geometry omits; calibrations have zero skew.)

    ``width``/``height``: size of the (binned, ROI-cropped) images in pixels. ``K`` (3x3), ``P`` (3x4): raw and
    rectified projection for those images. ``R`` (3x3): rectification rotation. ``roi``: ``(x_offset, y_offset,
    width, height)`` in full-resolution pixels. ``full_width``/``full_height``: CameraInfo's (unbinned) size.
    Arrays are read-only; rectification maps are built on first use and cached.
    """

    width: int
    height: int
    K: FloatArray
    D: FloatArray
    distortion_model: str
    R: FloatArray
    P: FloatArray
    binning_x: int
    binning_y: int
    roi: tuple[int, int, int, int]
    full_width: int
    full_height: int

    @classmethod
    def from_camera_info(cls, msg: object) -> CameraModel:
        """Model of a CameraInfo (rclpy, rosbags; ROS 1 upper-case K/D/R/P too).

        Binning 0 means 1, an all-zero ROI means the full image, an all-zero R means identity and an all-zero P
        means ``[K | 0]``. A zero size, a published size (after ROI and binning) over ``MAX_DECODED_PIXELS`` (64 Mpx, the bound on
        compressed images: rectification maps of that size take hundreds of MB), an all-zero K (uncalibrated), bad focal lengths, an
        unknown distortion model, a wrong number of D coefficients or an ROI outside the image raise
        :class:`CameraInfoError`.
        """
        full_width = get_int_field(msg, "width")
        full_height = get_int_field(msg, "height")
        if full_width == 0 or full_height == 0:
            raise CameraInfoError(f"CameraInfo has zero size: width={full_width}, height={full_height}")
        k = get_float_array_field(msg, ("k", "K"), 9)
        _check_finite("k", k)
        if not np.any(k):
            raise CameraInfoError("CameraInfo.k is all zero: the camera is uncalibrated")
        k_full = k.reshape(3, 3)
        _check_focal("CameraInfo.k", float(k_full[0, 0]), float(k_full[1, 1]), float(k_full[0, 2]), float(k_full[1, 2]))
        if not np.allclose(k_full[2], [0.0, 0.0, 1.0]):
            raise CameraInfoError(f"CameraInfo.k last row must be [0, 0, 1], got {k_full[2].tolist()}")
        model, d = _distortion(msg)
        r = get_float_array_field(msg, ("r", "R"), 9)
        _check_finite("r", r)
        r_mat = np.eye(3) if not np.any(r) else r.reshape(3, 3)
        if not np.allclose(r_mat @ r_mat.T, np.eye(3), atol=_ORTHONORMAL_TOL) or np.linalg.det(r_mat) < 0.0:
            raise CameraInfoError(f"CameraInfo.r must be a rotation matrix, got {r.tolist()}")
        p = get_float_array_field(msg, ("p", "P"), 12)
        _check_finite("p", p)
        p_full = np.hstack([k_full, np.zeros((3, 1))]) if not np.any(p) else p.reshape(3, 4)
        _check_focal("CameraInfo.p", float(p_full[0, 0]), float(p_full[1, 1]), float(p_full[0, 2]), float(p_full[1, 2]))
        if not np.allclose(p_full[2], [0.0, 0.0, 1.0, 0.0]):
            raise CameraInfoError(f"CameraInfo.p last row must be [0, 0, 1, 0], got {p_full[2].tolist()}")
        binning_x = max(1, get_int_field(msg, "binning_x"))
        binning_y = max(1, get_int_field(msg, "binning_y"))
        roi = _roi(get_field(msg, "roi"), full_width, full_height)
        width, height = roi[2] // binning_x, roi[3] // binning_y
        if width == 0 or height == 0:
            raise CameraInfoError(f"ROI {roi} with binning ({binning_x}, {binning_y}) leaves an empty image")
        if width * height > MAX_DECODED_PIXELS:  # the size of the published images, which the maps are built at
            raise CameraInfoError(f"CameraInfo image size {width}x{height} (after ROI and binning) is more than "
                                  f"{MAX_DECODED_PIXELS} pixels (MAX_DECODED_PIXELS, 64 Mpx)")
        adjust = np.diag([1.0 / binning_x, 1.0 / binning_y, 1.0]) @ np.array(
            [[1.0, 0.0, -roi[0]], [0.0, 1.0, -roi[1]], [0.0, 0.0, 1.0]]
        )
        return cls(
            width=width,
            height=height,
            K=_readonly(adjust @ k_full),
            D=_readonly(d),
            distortion_model=model,
            R=_readonly(r_mat.copy()),
            P=_readonly(adjust @ p_full),
            binning_x=binning_x,
            binning_y=binning_y,
            roi=roi,
            full_width=full_width,
            full_height=full_height,
        )

    @classmethod
    def from_intrinsics(cls, fx: float, fy: float, cx: float, cy: float, width: int, height: int) -> CameraModel:
        """Undistorted pinhole model (K = P, R = I) from intrinsics in pixels, for topics without CameraInfo."""
        values = [float(v) for v in (fx, fy, cx, cy)]
        _check_focal("intrinsics", *values)
        for name, size in (("width", width), ("height", height)):
            if isinstance(size, bool) or not isinstance(size, numbers.Integral) or size <= 0:
                raise CameraInfoError(f"{name} must be a positive integer, got {size!r}")
        k = np.array([[values[0], 0.0, values[2]], [0.0, values[1], values[3]], [0.0, 0.0, 1.0]])
        w, h = int(width), int(height)
        return cls(
            width=w,
            height=h,
            K=_readonly(k),
            D=_readonly(np.zeros(0)),
            distortion_model="none",
            R=_readonly(np.eye(3)),
            P=_readonly(np.hstack([k, np.zeros((3, 1))])),
            binning_x=1,
            binning_y=1,
            roi=(0, 0, w, h),
            full_width=w,
            full_height=h,
        )

    @property
    def is_distorted(self) -> bool:
        """True if any distortion coefficient is nonzero."""
        return bool(np.any(self.D))

    @property
    def needs_rectification(self) -> bool:
        """True if raw images must be remapped (distortion, a non-identity R, or P's 3x3 differing from K)."""
        return self.is_distorted or not np.allclose(self.R, np.eye(3)) or not np.allclose(self.P[:, :3], self.K)

    @property
    def raw_intrinsics(self) -> PinholeIntrinsics:
        """Intrinsics of the raw images, from K (valid for pixels only where there is no distortion)."""
        k = self.K
        return PinholeIntrinsics(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), self.width, self.height)

    @property
    def rectified_intrinsics(self) -> PinholeIntrinsics:
        """Intrinsics of rectified images (``image_rect*`` topics and :meth:`rectify_image` output), from P."""
        p = self.P
        return PinholeIntrinsics(float(p[0, 0]), float(p[1, 1]), float(p[0, 2]), float(p[1, 2]), self.width, self.height)

    @cached_property
    def rectification_maps(self) -> tuple[npt.NDArray[np.int16], npt.NDArray[np.uint16]]:
        """``cv2.remap`` maps (CV_16SC2 fixed point, 1/32 px, as image_geometry) from rectified to raw pixels."""
        size = (self.width, self.height)
        new_k = np.ascontiguousarray(self.P[:, :3])
        if self.distortion_model == "equidistant":
            map1, map2 = cv2.fisheye.initUndistortRectifyMap(self.K, self.D, self.R, new_k, size, cv2.CV_16SC2)
        else:
            map1, map2 = cv2.initUndistortRectifyMap(self.K, self.D, self.R, new_k, size, cv2.CV_16SC2)
        return np.asarray(map1, dtype=np.int16), np.asarray(map2, dtype=np.uint16)

    def rectified_coverage(self) -> float:
        """Fraction of the rectified image's pixels whose source lies inside the raw image (1.0 when
        :attr:`needs_rectification` is False); the rest of :meth:`rectify_image`'s output is black. A calibration whose
        D or P does not belong to its K (e.g. ``k1 = 1e30``) gives nearly 0."""
        if not self.needs_rectification:
            return 1.0
        xy = self.rectification_maps[0]
        inside = (xy[..., 0] >= 0) & (xy[..., 0] < self.width) & (xy[..., 1] >= 0) & (xy[..., 1] < self.height)
        return float(np.count_nonzero(inside)) / float(inside.size)

    def rectify_image(self, image: npt.NDArray[Any], interpolation: int = cv2.INTER_LINEAR) -> npt.NDArray[Any]:
        """Raw ``(height, width[, C])`` image -> rectified image with :attr:`rectified_intrinsics`.

        Returns ``image`` itself when :attr:`needs_rectification` is False; pixels mapping outside the raw image
        become 0.
        """
        if not isinstance(image, np.ndarray) or image.ndim not in (2, 3):
            raise ImageLayoutError(f"image must be a (H, W) or (H, W, C) ndarray, got {getattr(image, 'shape', image)}")
        if image.shape[:2] != (self.height, self.width):
            raise ImageLayoutError(
                f"image shape {image.shape[:2]} does not match the camera's (height, width) = ({self.height}, {self.width})"
            )
        if not self.needs_rectification:
            return image
        map1, map2 = self.rectification_maps
        return np.asarray(cv2.remap(image, map1, map2, interpolation, borderMode=cv2.BORDER_CONSTANT))

    def undistort_points(self, points_px: npt.ArrayLike) -> FloatArray:
        """Raw-image pixels ``(N, 2)`` -> rectified-image pixels ``(N, 2)`` (iterative inverse, to 1e-12)."""
        try:
            points = np.asarray(points_px, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ImageLayoutError(f"points_px must be numbers of shape (N, 2): {exc}") from exc
        if points.ndim != 2 or points.shape[1] != 2 or not np.all(np.isfinite(points)):
            raise ImageLayoutError(f"points_px must be finite with shape (N, 2), got shape {points.shape}")
        if points.shape[0] == 0:
            return np.zeros((0, 2))
        src = points.reshape(-1, 1, 2)
        new_p = np.ascontiguousarray(self.P[:, :3])
        if self.distortion_model == "equidistant":
            out = cv2.fisheye.undistortPoints(src, self.K, self.D, R=self.R, P=new_p, criteria=_UNDISTORT_CRITERIA)
        elif hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x exports the overload with criteria under this name
            out = cv2.undistortPointsIter(src, self.K, self.D, self.R, new_p, _UNDISTORT_CRITERIA)
        else:
            out = cv2.undistortPoints(src, self.K, self.D, R=self.R, P=new_p, criteria=_UNDISTORT_CRITERIA)
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)


MIN_RECTIFIED_COVERAGE = 0.1
"""A calibration whose rectification maps less than this fraction of each frame inside the raw image is unusable: its D
or P does not belong to its K. (Calibrations measured in a review kept >= 0.58 with alpha = 1, fisheyes >= 0.97, the
right camera of a stereo pair verged by 17 deg 0.23.)"""


def check_rectified_coverage(model: CameraModel, minimum: float = MIN_RECTIFIED_COVERAGE) -> None:
    """Raise ``CameraInfoError`` if rectifying raw images with ``model`` keeps less than ``minimum`` of each image
    (:meth:`CameraModel.rectified_coverage`; builds the rectification maps once)."""
    coverage = model.rectified_coverage()
    if coverage < minimum:
        raise CameraInfoError(
            f"rectifying with this CameraInfo keeps only {100 * coverage:.1f} % of each image (the rest maps "
            f"outside the raw image): its distortion or P does not fit its K (D={model.D.tolist()})"
        )


def camera_info_key(msg: Any) -> Tuple[Any, ...]:
    """Hashable content of a CameraInfo (size, model, K, D, R, P, binning, ROI; ROS 2 or ROS 1 field names); NaNs
    compare equal (bytes). Equal keys give equal :class:`CameraModel` s, so a stream that repeats its CameraInfo is
    parsed (and its maps built) once. Raises ``MessageFieldError`` for a message without those fields."""
    roi = get_field(msg, "roi")
    arrays = tuple(get_float_array_field(msg, (n.lower(), n), None).tobytes() for n in "KDRP")
    scalars = [get_field(msg, n) for n in ("width", "height", "distortion_model", "binning_x", "binning_y")]
    scalars += [get_field(roi, n) for n in ("x_offset", "y_offset", "width", "height", "do_rectify")]
    return (*arrays, *(int(v) if isinstance(v, numbers.Integral) else repr(v) for v in scalars))


def usable_camera_model(msg: Any, rectified: bool) -> CameraModel:
    """The camera model of a CameraInfo for raw images (its rectification must keep ``MIN_RECTIFIED_COVERAGE`` of each
    image: :func:`check_rectified_coverage`) or for already ``rectified`` ones (not checked). Raises ``MsgAdapterError``."""
    model = CameraModel.from_camera_info(msg)
    if not rectified:
        check_rectified_coverage(model)
    return model


class CameraInfoStream:
    """The camera model of a stream of CameraInfo messages (:func:`usable_camera_model`), rebuilt only when their
    content changes (drivers repeat one with every image). A content refused with ``CameraInfoError`` is refused again
    without rework; any refusal keeps the last model."""

    def __init__(self, rectified: bool) -> None:
        self.rectified = rectified
        self.model: Optional[CameraModel] = None
        self._key: Optional[Tuple[Any, ...]] = None
        self._refused: Optional[Tuple[Tuple[Any, ...], str]] = None  # the last refused content's key and why

    def update(self, msg: Any) -> bool:
        """Take a CameraInfo; True if :attr:`model` was rebuilt (content changed). Raises ``MsgAdapterError``
        (``MessageFieldError`` for a message without CameraInfo's fields, ``CameraInfoError`` for an unusable one)."""
        key = camera_info_key(msg)
        if key == self._key:
            return False
        if self._refused is not None and key == self._refused[0]:
            raise CameraInfoError(self._refused[1])  # a new exception: re-raising one object would grow its traceback
        try:
            model = usable_camera_model(msg, self.rectified)
        except CameraInfoError as exc:
            self._refused = (key, str(exc))
            raise
        self.model, self._key = model, key
        return True


def _distortion(msg: object) -> tuple[str, FloatArray]:
    """Checked ``(distortion_model, D)``; ``""``/``"none"`` with no or all-zero D becomes ``"none"``."""
    model = get_field(msg, "distortion_model")
    if not isinstance(model, str):
        raise CameraInfoError(f"CameraInfo.distortion_model must be a str, got {type(model).__name__}")
    d = get_float_array_field(msg, ("d", "D"), None)
    _check_finite("d", d)
    if model in _NO_DISTORTION:
        if np.any(d):
            raise CameraInfoError(f"CameraInfo.distortion_model is {model!r} but d is nonzero: {d.tolist()}")
        return "none", np.zeros(0)
    expected = DISTORTION_COEFFICIENTS.get(model)
    if expected is None:
        supported = ", ".join([*DISTORTION_COEFFICIENTS, "none"])
        raise CameraInfoError(f"unknown CameraInfo.distortion_model {model!r}; supported: {supported}")
    if d.size == 0:  # a known model with no coefficients: no distortion, as image_geometry reads an empty D
        return "none", np.zeros(0)
    if d.size not in expected:
        sizes = " or ".join(str(n) for n in expected)
        raise CameraInfoError(f"distortion_model {model!r} needs {sizes} coefficients in d, got {d.size}")
    return model, d.copy()


def _roi(roi: object, full_width: int, full_height: int) -> tuple[int, int, int, int]:
    """``(x_offset, y_offset, width, height)`` in full-resolution pixels; all zero means the full image."""
    try:
        x, y, w, h = (get_int_field(roi, name) for name in ("x_offset", "y_offset", "width", "height"))
    except MessageFieldError as exc:
        raise CameraInfoError(f"CameraInfo.roi: {exc}") from exc
    if x == y == w == h == 0:
        return 0, 0, full_width, full_height
    if w == 0 or h == 0 or x + w > full_width or y + h > full_height:
        raise CameraInfoError(
            f"CameraInfo.roi (x_offset={x}, y_offset={y}, width={w}, height={h}) is empty or outside "
            f"the {full_width}x{full_height} image"
        )
    return x, y, w, h
