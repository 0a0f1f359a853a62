"""Camera models of the synthetic recordings: pinhole + ``plumb_bob`` or ``equidistant`` distortion.

Pixel convention (OpenCV's): integer pixel indices ``(u, v)`` are pixel centres. Normalised image
coordinates ``(x, y)`` are ``(X / Z, Y / Z)`` of a point in the ROS optical frame (x right, y down,
z forward). Distortion maps undistorted normalised coordinates to distorted normalised coordinates;
the intrinsics ``(fx, fy, cx, cy)`` (pixels) then map those to pixels.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

DISTORTION_MODELS = ("none", "plumb_bob", "equidistant")
"""``none``: no distortion; ``plumb_bob``: D = [k1, k2, p1, p2, k3] (OpenCV/ROS radial-tangential);
``equidistant``: D = [k1, k2, k3, k4] (OpenCV fisheye / Kalibr equidistant)."""


@dataclass(frozen=True)
class CameraSpec:
    """Intrinsics (pixels) and distortion of a camera of ``width`` x ``height`` pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str = "none"
    distortion: tuple[float, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera size must be positive, got {self.width}x{self.height}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.distortion_model not in DISTORTION_MODELS:
            raise ValueError(f"distortion_model must be one of {DISTORTION_MODELS}, got {self.distortion_model!r}")
        expected = {"none": (0,), "plumb_bob": (4, 5), "equidistant": (4,)}[self.distortion_model]
        if len(self.distortion) not in expected and not (self.distortion_model == "none" and not any(self.distortion)):
            raise ValueError(
                f"{self.distortion_model} needs {' or '.join(map(str, expected))} coefficients, "
                f"got {len(self.distortion)}"
            )

    @property
    def K(self) -> FloatArray:  # noqa: N802 - the usual name of the camera matrix
        """3x3 camera matrix (pixels)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def is_distorted(self) -> bool:
        """True when the distortion model is not the identity."""
        return self.distortion_model != "none" and any(c != 0.0 for c in self.distortion)

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """``(fx, fy, cx, cy)`` in pixels."""
        return (self.fx, self.fy, self.cx, self.cy)

    def ros_distortion(self) -> list[float]:
        """Coefficients as a ROS CameraInfo ``d`` (plumb_bob: 5 values, padded with k3 = 0)."""
        d = [float(c) for c in self.distortion]
        if self.distortion_model == "plumb_bob" and len(d) == 4:
            d.append(0.0)
        if self.distortion_model == "none":
            return [0.0] * 5
        return d

    def ros_distortion_model(self) -> str:
        """``distortion_model`` string of a ROS CameraInfo (an undistorted camera is ``plumb_bob`` with zeros)."""
        return "equidistant" if self.distortion_model == "equidistant" else "plumb_bob"

    def distort(self, x_in: npt.ArrayLike, y_in: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Undistorted normalised coordinates -> distorted normalised coordinates (same shape)."""
        x: FloatArray = np.asarray(x_in, dtype=np.float64)
        y: FloatArray = np.asarray(y_in, dtype=np.float64)
        if not self.is_distorted:
            return x, y
        c = list(self.distortion)
        if self.distortion_model == "plumb_bob":
            k1, k2, p1, p2 = c[:4]
            k3 = c[4] if len(c) > 4 else 0.0
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            return np.asarray(xd, np.float64), np.asarray(yd, np.float64)
        k1, k2, k3, k4 = c
        r = np.sqrt(x * x + y * y)
        theta = np.arctan(r)
        t2 = theta * theta
        theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        scale = np.where(r > 1e-12, theta_d / np.maximum(r, 1e-12), 1.0)
        return np.asarray(x * scale, np.float64), np.asarray(y * scale, np.float64)

    def undistort(self, xd_in: npt.ArrayLike, yd_in: npt.ArrayLike, iterations: int = 30) -> tuple[FloatArray, FloatArray]:
        """Distorted -> undistorted normalised coordinates by Newton's method (numerical Jacobian)."""
        xd: FloatArray = np.asarray(xd_in, dtype=np.float64)
        yd: FloatArray = np.asarray(yd_in, dtype=np.float64)
        if not self.is_distorted:
            return xd, yd
        x, y = xd.copy(), yd.copy()
        h = 1e-7
        for _ in range(iterations):
            fx0, fy0 = self.distort(x, y)
            ex, ey = fx0 - xd, fy0 - yd
            ax, ay = self.distort(x + h, y)
            bx, by = self.distort(x, y + h)
            j11, j21 = (ax - fx0) / h, (ay - fy0) / h
            j12, j22 = (bx - fx0) / h, (by - fy0) / h
            det = j11 * j22 - j12 * j21
            det = np.where(np.abs(det) < 1e-12, 1e-12, det)
            x = x - (j22 * ex - j12 * ey) / det
            y = y - (-j21 * ex + j11 * ey) / det
            if max(float(np.max(np.abs(ex), initial=0.0)), float(np.max(np.abs(ey), initial=0.0))) < 1e-13:
                break
        return np.asarray(x, np.float64), np.asarray(y, np.float64)

    def project(self, points_opt: npt.ArrayLike) -> FloatArray:
        """Pixels ``(..., 2)`` of points ``(..., 3)`` in the optical frame (metres); requires Z > 0."""
        p = np.asarray(points_opt, dtype=np.float64)
        z = p[..., 2]
        xd, yd = self.distort(p[..., 0] / z, p[..., 1] / z)
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=-1)

    def pixels_to_rays(self, u: npt.ArrayLike, v: npt.ArrayLike) -> FloatArray:
        """Rays ``(..., 3)`` with Z = 1 (optical frame) through pixels ``(u, v)``."""
        x, y = self.undistort((np.asarray(u, np.float64) - self.cx) / self.fx, (np.asarray(v, np.float64) - self.cy) / self.fy)
        return np.stack([x, y, np.ones_like(x)], axis=-1)

    @cached_property
    def pixel_rays(self) -> FloatArray:
        """Rays ``(H, W, 3)`` with Z = 1 through every pixel centre, computed once per camera."""
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        rays = self.pixels_to_rays(u, v)
        if self.is_distorted:
            back = self.project(rays)
            err = float(np.max(np.abs(back - np.stack([u, v], axis=-1))))
            if err > 1e-3:
                raise ValueError(f"distortion {self.distortion} is not invertible over the image (residual {err:.3g} px)")
        return rays

    def scaled(self, factor: float) -> CameraSpec:
        """The same camera with the image scaled by ``factor`` (pixel centres kept consistent)."""
        w, h = round(self.width * factor), round(self.height * factor)
        sx, sy = w / self.width, h / self.height
        return CameraSpec(
            w, h, self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5,
            self.distortion_model, self.distortion,
        )


def euroc_cam0() -> CameraSpec:
    """EuRoC MAV cam0 (MT9M034, 752x480): intrinsics and radial-tangential coefficients of its sensor.yaml."""
    return CameraSpec(
        752, 480, 458.654, 457.296, 367.215, 248.375, "plumb_bob",
        (-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05),
    )


def realsense_infra1() -> CameraSpec:
    """RealSense D435-like infra1 stream at 848x480, rectified (no distortion), as realsense-ros publishes it."""
    return CameraSpec(848, 480, 426.0, 426.0, 424.0, 240.0, "none", ())


def pinhole(width: int, height: int, fov_x_deg: float = 90.0) -> CameraSpec:
    """Undistorted camera with the principal point at the image centre and square pixels."""
    f = 0.5 * width / np.tan(np.radians(fov_x_deg) / 2.0)
    return CameraSpec(width, height, float(f), float(f), (width - 1) / 2.0, (height - 1) / 2.0)
