"""Camera model of the image stream: latest CameraInfo (rebuilt only when it changes) or fx/fy/cx/cy parameters.

Rectification rule (``rectified_input``): ``true`` -> images are used as they are; ``false`` -> images are
remapped with the CameraInfo's K, D, R, P when it needs it (nonzero D, R != I or P != K; a no-op otherwise);
``auto`` -> ``true`` if the image topic's last name starts with ``image_rect`` (e.g. RealSense
``.../image_rect_raw``), else ``false``. Either way the network gets P's intrinsics (image_geometry's rule).
"""
from __future__ import annotations

import dataclasses
import threading
from typing import Any, Optional, Tuple

import numpy as np
import numpy.typing as npt

from msg_adapters import CameraInfoStream, CameraModel, is_rectified_topic

from .errors import TartanVOError
from .preprocess import Intrinsics

UInt8Image = npt.NDArray[np.uint8]


class FrameRejected(TartanVOError):
    """A frame cannot be used; ``reason`` is a drop-counter name, the message says why."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def parameter_camera_model(intrinsics_px: Tuple[float, float, float, float], d: Tuple[float, ...], width: int, height: int) -> CameraModel:
    """Camera of fx, fy, cx, cy (px) and plumb_bob ``d`` for ``width`` x ``height`` images; rectified image keeps K."""
    model = CameraModel.from_intrinsics(*intrinsics_px, width, height)
    if not any(d):
        return model
    if len(d) != 5 or not all(np.isfinite(d)):
        raise ValueError(f"distortion must be 5 finite plumb_bob coefficients, got {list(d)}")
    return dataclasses.replace(model, D=np.array(d, dtype=np.float64), distortion_model="plumb_bob")


class CameraState:
    """Turns decoded BGR frames into (rectified frame, intrinsics) for the pipeline."""

    def __init__(
        self,
        rectified_input: str,
        image_topic: str,
        intrinsics_px: Optional[Tuple[float, float, float, float]],
        distortion: Tuple[float, ...] = (0.0,) * 5,
    ) -> None:
        if rectified_input not in ("auto", "true", "false"):
            raise ValueError(f"rectified_input must be auto, true or false, got {rectified_input!r}")
        self.already_rectified = rectified_input == "true" or (rectified_input == "auto" and is_rectified_topic(image_topic))
        self._param_px = intrinsics_px
        self._param_d = tuple(float(v) for v in distortion)
        self._lock = threading.Lock()
        self._info = CameraInfoStream(self.already_rectified)
        self._info_model: Optional[CameraModel] = None
        self._param_model: Optional[CameraModel] = None

    @property
    def has_camera_info(self) -> bool:
        return self._info_model is not None

    @property
    def parameter_model_used(self) -> bool:
        """Frames were prepared with the fx/fy/cx/cy parameters (before any CameraInfo)."""
        return self._param_model is not None

    def update_camera_info(self, msg: Any) -> bool:
        """Take a CameraInfo; True if the model was rebuilt (content changed). Raises ``CameraInfoError``, also when
        rectifying with it would keep less than ``msg_adapters.MIN_RECTIFIED_COVERAGE`` of each frame (its D or P does not fit
        its K).

        A rejected CameraInfo leaves the last valid model in use (the same content again is refused without rework).
        """
        if not self._info.update(msg):
            return False
        with self._lock:  # the frames' thread reads it (the stream itself is only used by this, the CameraInfo one)
            self._info_model = self._info.model
        return True

    def _model_for(self, width: int, height: int) -> CameraModel:
        """The CameraInfo model, else one from parameters for this image size; ``FrameRejected`` if neither."""
        with self._lock:
            if self._info_model is not None:
                return self._info_model
        if self._param_px is None:
            raise FrameRejected("no_intrinsics", "no CameraInfo received and fx/fy parameters not set: waiting")
        if self._param_model is None or (self._param_model.width, self._param_model.height) != (width, height):
            self._param_model = parameter_camera_model(self._param_px, self._param_d, width, height)
        return self._param_model

    def prepare(self, image: UInt8Image) -> Tuple[UInt8Image, Intrinsics]:
        """(rectified image, its intrinsics) for an (H, W) gray or (H, W, 3) BGR frame; raises ``FrameRejected``."""
        height, width = int(image.shape[0]), int(image.shape[1])
        model = self._model_for(width, height)
        if (model.width, model.height) != (width, height):
            raise FrameRejected(
                "size_mismatch", f"image is {width}x{height} but the CameraInfo describes {model.width}x{model.height}"
            )
        out = image if self.already_rectified else model.rectify_image(image)
        k = model.rectified_intrinsics
        return np.ascontiguousarray(out), Intrinsics(k.fx, k.fy, k.cx, k.cy, width, height)
