"""Recordings the harness reads: ROS 2 bags (sqlite3, mcap), ROS 1 ``.bag`` files and EuRoC ASL folders.

A :class:`Recording` yields raw camera frames (``stamp_ns`` from the image header, BGR pixels as recorded)
with the :class:`msg_adapters.CameraModel` that describes them, and lists its topics. Bag images are
``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage`` (image_transport's ``compressed`` transport, JPEG or
PNG, on ``<image topic>/compressed``). Messages that cannot be decoded are skipped and counted in
:class:`SkipCounter`, so a partly corrupt bag is still evaluated.

Topic auto-detection (first match; ``--image-topic`` etc. override it):

- image (:func:`pick_image_topic`): :data:`IMAGE_TOPICS` (EuRoC, realsense-ros infra1 and colour) as
  ``sensor_msgs/Image``, then the same names with ``/compressed`` as ``sensor_msgs/CompressedImage``, else the
  only ``sensor_msgs/Image`` topic, else (no ``sensor_msgs/Image`` topic at all) the only
  ``sensor_msgs/CompressedImage`` topic (raw images are preferred where a camera is recorded both ways);
- camera info: ``camera_info`` next to the image topic (``/cam0/camera_info``, ``.../infra1/camera_info``; for
  ``/cam0/image_raw/compressed`` also ``/cam0/camera_info``);
- ground truth: :data:`GROUND_TRUTH_TOPICS` (Vicon, Leica, T265 odometry).
"""
from __future__ import annotations

import functools
import importlib
import sqlite3
import struct
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import cv2
import numpy as np
import numpy.typing as npt
import yaml

from msg_adapters import (
    DISTORTION_COEFFICIENTS,
    CameraInfoStream,
    CameraModel,
    base_image_topic,
    compressed_image_to_mono8_or_bgr8,
    header_stamp_ns,
    image_to_mono8_or_bgr8,
    is_rectified_topic,
    usable_camera_model,
)
from msg_adapters.compressed import TRANSPORT_SUFFIX
from msg_adapters.errors import MsgAdapterError
from tartanvo_ros.evaluation.io import INT64_MAX, INT64_MIN
from tartanvo_ros.replay.errors import NotEuRoCError, RecordingError, TopicError

FloatArray = npt.NDArray[np.float64]

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
IMAGE_TYPES: tuple[str, ...] = (IMAGE_TYPE, COMPRESSED_IMAGE_TYPE)
"""Message types of an image topic, raw first (the order auto-detection prefers them in)."""
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"

IMAGE_TOPICS: tuple[str, ...] = (
    "/cam0/image_raw",
    "/camera/camera/infra1/image_rect_raw",
    "/camera/infra1/image_rect_raw",
    "/camera/camera/color/image_raw",
    "/camera/color/image_raw",
)
"""Image topics tried in order: EuRoC, realsense-ros >= 4.51 and older infra1, then colour."""

GROUND_TRUTH_TOPICS: tuple[str, ...] = (
    "/vicon/firefly_sbx/firefly_sbx",
    "/leica/position",
    "/camera/pose/sample",
    "/camera/odom/sample",
)
"""Ground-truth topics tried in order: EuRoC Vicon, EuRoC Leica, T265 (realsense-ros 4.x, 2.x)."""

BAG_SUFFIXES = (".bag", ".mcap", ".db3")


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a recording: name, ROS 2 style message type and message count."""

    name: str
    msgtype: str
    count: int


@dataclass
class SkipCounter:
    """Messages skipped while reading, counted by reason (e.g. ``undecodable image``)."""

    reasons: Counter[str] = field(default_factory=Counter)

    def add(self, reason: str) -> None:
        self.reasons[reason] += 1

    @property
    def total(self) -> int:
        return sum(self.reasons.values())

    def describe(self) -> str:
        """``"3 (2 undecodable image, 1 no camera_info yet)"`` or ``"0"``."""
        if not self.reasons:
            return "0"
        return f"{self.total} (" + ", ".join(f"{n} {r}" for r, n in self.reasons.most_common()) + ")"


@dataclass(frozen=True)
class RawFrame:
    """One camera frame as recorded: ``stamp_ns`` (header stamp), ``image``, its camera model.

    ``image`` is uint8, (H, W) for a gray camera (mono8/mono16 messages, gray PNGs) and (H, W, 3) BGR otherwise
    (``msg_adapters.image_to_mono8_or_bgr8``).

    ``rectified`` is True when the pixels are already rectified (``image_rect*`` topics).
    """

    stamp_ns: int
    image: npt.NDArray[np.uint8]
    camera: CameraModel
    rectified: bool


def format_topics(topics: Sequence[TopicInfo]) -> str:
    """``"/a (sensor_msgs/msg/Image, 10 msgs), /b (...)"`` for error messages and ``--list``."""
    if not topics:
        return "none"
    return ", ".join(f"{t.name} ({t.msgtype}, {t.count} msgs)" for t in topics)


def pick_topic(
    topics: Sequence[TopicInfo], override: Optional[str], candidates: Sequence[str], msgtypes: Sequence[str], what: str
) -> Optional[TopicInfo]:
    """The topic for ``what``: ``override`` (must exist with a type in ``msgtypes``), else the first candidate present.

    Without an override and candidate, the only topic of a type in ``msgtypes`` is taken; None if there is none.
    """
    by_name = {t.name: t for t in topics}
    if override is not None:
        found = by_name.get(override)
        if found is None:
            raise TopicError(f"{what} topic {override} not found; topics: {format_topics(topics)}")
        if found.msgtype not in msgtypes:
            raise TopicError(f"{what} topic {override} has type {found.msgtype}, expected one of {list(msgtypes)}")
        return found
    for name in candidates:
        if name in by_name and by_name[name].msgtype in msgtypes:
            return by_name[name]
    typed = [t for t in topics if t.msgtype in msgtypes]
    return typed[0] if len(typed) == 1 else None


def pick_image_topic(topics: Sequence[TopicInfo], override: Optional[str]) -> Optional[TopicInfo]:
    """The image topic: ``override`` (must exist as Image or CompressedImage), else the first of :data:`IMAGE_TOPICS`
    as Image, then of ``<IMAGE_TOPICS>/compressed`` as CompressedImage, else the only Image topic, else (a bag with
    no Image topic at all) the only CompressedImage topic; None if there is none or the choice is ambiguous."""
    if override is not None:
        return pick_topic(topics, override, (), IMAGE_TYPES, "image")
    by_name = {t.name: t for t in topics}
    compressed = tuple(f"{name}/{TRANSPORT_SUFFIX}" for name in IMAGE_TOPICS)
    for names, msgtype in ((IMAGE_TOPICS, IMAGE_TYPE), (compressed, COMPRESSED_IMAGE_TYPE)):
        for name in names:
            if name in by_name and by_name[name].msgtype == msgtype:
                return by_name[name]
    raw = [t for t in topics if t.msgtype == IMAGE_TYPE]
    typed = raw or [t for t in topics if t.msgtype == COMPRESSED_IMAGE_TYPE]  # several raw topics: ambiguous, no guess
    return typed[0] if len(typed) == 1 else None


def camera_info_topic_for(image_topic: str) -> str:
    """``/ns/image_raw`` and ``/ns/image_raw/compressed`` -> ``/ns/camera_info`` (the image_transport convention)."""
    return base_image_topic(image_topic).rstrip("/").rsplit("/", 1)[0] + "/camera_info"


def is_bag(path: Path) -> bool:
    """True for a ROS 1 ``.bag``, a raw ``.mcap``/``.db3`` file or a ROS 2 bag folder (``metadata.yaml``)."""
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.suffix in BAG_SUFFIXES


def is_euroc(path: Path) -> bool:
    """True for a EuRoC ASL folder (``mav0/cam0/data.csv``), given as the folder or its ``mav0``."""
    return (path / "mav0" / "cam0" / "data.csv").is_file() or (path / "cam0" / "data.csv").is_file()


class BagRecording:
    """A ROS 1 bag or ROS 2 bag (folder, or a raw ``.mcap`` / ``.db3`` file), read with rosbags' AnyReader."""

    def __init__(self, path: Path) -> None:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore

        self.path = path
        self.name = path.stem if path.is_file() else path.name
        self.skipped = SkipCounter()
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self._read_errors = _read_errors()
        try:
            self._reader: Any = AnyReader([path], default_typestore=self.typestore)  # FileNotFoundError if missing
            self._reader.open()
        except (AnyReaderError, sqlite3.DatabaseError, OSError, ValueError, KeyError, IndexError, EOFError) as exc:
            raise RecordingError(f"cannot read bag {path}: truncated, corrupt or not a bag ({exc})") from None
        except Exception as exc:  # noqa: BLE001 - rosbags raises many storage-specific types on corrupt input
            raise RecordingError(f"cannot read bag {path}: {type(exc).__name__}: {exc}") from None

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> BagRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def topics(self) -> list[TopicInfo]:
        """Topics with their message types and counts, sorted by name."""
        counts: dict[tuple[str, str], int] = {}
        for c in self._reader.connections:
            key = (c.topic, c.msgtype)
            counts[key] = counts.get(key, 0) + int(c.msgcount)
        return [TopicInfo(t, m, n) for (t, m), n in sorted(counts.items())]

    def _raw_messages(self, topics: Sequence[str]) -> Iterator[tuple[Any, int, bytes]]:
        """``(connection, bag time ns, raw bytes)`` of ``topics``; a read failure (truncated or corrupt storage)
        raises :class:`RecordingError` naming the file, the topics and how far the read got."""
        connections = [c for c in self._reader.connections if c.topic in topics]
        if not connections:
            return
        read = 0
        try:
            for connection, bag_ns, raw in self._reader.messages(connections=connections):
                read += 1
                yield connection, int(bag_ns), raw
        except self._read_errors as exc:
            raise RecordingError(
                f"bag {self.path} is truncated or corrupt: reading {', '.join(topics)} failed after {read} messages "
                f"({type(exc).__name__}: {exc})"
            ) from None

    def messages(self, topics: Sequence[str]) -> Iterator[tuple[str, int, Any]]:
        """``(topic, bag time ns, message)`` in bag-time order; undecodable messages are skipped and counted."""
        for connection, bag_ns, raw in self._raw_messages(topics):
            try:
                msg = self._reader.deserialize(raw, connection.msgtype)
            except Exception:  # noqa: BLE001 - any decoding failure of one message only skips that message
                self.skipped.add(f"undecodable {connection.topic} message")
                continue
            yield connection.topic, bag_ns, msg

    def log_time_span(self, topic: str) -> Optional[tuple[int, int]]:
        """First and last log time (ns) of ``topic``'s messages, read without decoding them; None if it has none."""
        times = [t for _, t, _ in self._raw_messages([topic])]
        return (min(times), max(times)) if times else None

    def header_stamp_span(self, topic: str) -> Optional[tuple[int, int]]:
        """First and last stamp (ns) of ``topic``'s messages as frames get them (:func:`message_stamp_ns`); None if
        it has none. Decodes each message (its pixels are not converted)."""
        stamps: list[int] = []
        for _, bag_ns, msg in self.messages([topic]):
            try:
                stamps.append(message_stamp_ns(msg, bag_ns))
            except MsgAdapterError:
                continue
        return (min(stamps), max(stamps)) if stamps else None

    def frames(
        self, image_topic: str, info_topic: Optional[str], rectified: bool, camera: Optional[CameraModel] = None
    ) -> Iterator[RawFrame]:
        """Decoded frames of ``image_topic`` (Image or CompressedImage) with ``camera``, or else the latest
        CameraInfo of ``info_topic``.

        Frames before the first CameraInfo use the first one (drivers may log an image just before its
        CameraInfo). ``rectified``: the pixels are already rectified (``image_rect*`` topics).
        """
        stream = CameraInfoStream(rectified)  # parses a repeated CameraInfo once
        if camera is None:
            if info_topic is None:
                raise TopicError(f"{self.path}: neither a camera_info topic nor a calibration for {image_topic}")
            camera = self._first_camera(info_topic, stream)
        topics = [image_topic] if info_topic is None else [image_topic, info_topic]
        compressed = self._msgtype(image_topic) == COMPRESSED_IMAGE_TYPE
        for topic, bag_ns, msg in self.messages(topics):
            if topic == info_topic:
                try:
                    if stream.update(msg) and stream.model is not None:
                        camera = stream.model
                except MsgAdapterError:
                    self.skipped.add("unusable camera_info")
                continue
            frame = _decode_frame(msg, bag_ns, camera, rectified, compressed)
            if frame is None:
                self.skipped.add("undecodable image")
                continue
            yield frame

    def _msgtype(self, topic: str) -> Optional[str]:
        """The message type of ``topic``'s first connection; None if the bag has no such topic."""
        return next((c.msgtype for c in self._reader.connections if c.topic == topic), None)

    def _first_camera(self, info_topic: str, stream: CameraInfoStream) -> CameraModel:
        """The camera model of the first usable CameraInfo on ``info_topic`` (a separate, short read), taken by ``stream``."""
        last_error = ""
        for _, _, msg in self.messages([info_topic]):
            try:
                if stream.update(msg) and stream.model is not None:
                    return stream.model
            except MsgAdapterError as exc:
                last_error = str(exc)
        raise TopicError(f"{self.path}: no usable CameraInfo on {info_topic}" + (f" (the last: {last_error})" if last_error else ""))


@functools.cache
def _read_errors() -> tuple[type[BaseException], ...]:
    """What rosbags and its storage plugins raise reading a truncated or corrupt bag (apsw: sqlite3, zstd: compression)."""
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Ros1ReaderError
    from rosbags.rosbag2 import ReaderError as Ros2ReaderError

    errors: list[type[BaseException]] = [
        AnyReaderError, Ros1ReaderError, Ros2ReaderError, sqlite3.DatabaseError, OSError, EOFError, ValueError,
        KeyError, IndexError, OverflowError, struct.error, RuntimeError,  # RuntimeError: lz4 on a corrupt chunk
    ]
    for module, name in (("apsw", "Error"), ("compression.zstd", "ZstdError"), ("backports.zstd", "ZstdError")):
        try:
            errors.append(getattr(importlib.import_module(module), name))
        except (ImportError, AttributeError):
            continue
    return tuple(errors)


def message_stamp_ns(msg: Any, bag_ns: int) -> int:
    """A bag message's stamp: its header stamp, or the bag's log time ``bag_ns`` where the header stamp is zero
    (drivers that leave it unset). Raises ``MsgAdapterError`` for an unusable header."""
    stamp_ns = header_stamp_ns(msg)
    return stamp_ns if stamp_ns > 0 else bag_ns


def _decode_frame(msg: Any, bag_ns: int, camera: CameraModel, rectified: bool, compressed: bool) -> Optional[RawFrame]:
    """A RawFrame of an Image (``compressed`` False) or CompressedImage message, or None if its pixels (encoding,
    format, compressed bytes), size or stamp are unusable."""
    try:
        image = compressed_image_to_mono8_or_bgr8(msg) if compressed else image_to_mono8_or_bgr8(msg)
        stamp_ns = message_stamp_ns(msg, bag_ns)
    except MsgAdapterError:
        return None
    if image.shape[:2] != (camera.height, camera.width):
        return None
    return RawFrame(stamp_ns, np.ascontiguousarray(image), camera, rectified)


def read_euroc_yaml(path: Path) -> dict[str, Any]:
    """A EuRoC ``sensor.yaml`` (its ``%YAML:1.0`` directive line is dropped: PyYAML rejects it)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise NotEuRoCError(f"cannot read {path}: {exc}") from None
    lines = [line for line in text.splitlines() if not line.startswith("%")]
    try:
        data = yaml.safe_load("\n".join(lines))
    except yaml.YAMLError as exc:
        raise NotEuRoCError(f"{path} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise NotEuRoCError(f"{path} is not a EuRoC sensor.yaml (no mapping)")
    return data


def euroc_T_BS(sensor: dict[str, Any], path: Path) -> FloatArray:
    """``T_BS`` (sensor in body, 4x4) of a EuRoC sensor.yaml."""
    try:
        data = np.asarray(sensor["T_BS"]["data"], dtype=np.float64).reshape(4, 4)
    except (KeyError, TypeError, ValueError) as exc:
        raise NotEuRoCError(f"{path}: T_BS missing or not 16 numbers ({exc})") from None
    if not np.allclose(data[3], [0, 0, 0, 1]) or not np.allclose(data[:3, :3] @ data[:3, :3].T, np.eye(3), atol=1e-4):
        raise NotEuRoCError(f"{path}: T_BS is not a rigid transform: {data.tolist()}")
    det = float(np.linalg.det(data[:3, :3]))
    if det <= 0.0:
        raise NotEuRoCError(f"{path}: T_BS rotation has determinant {det:.6g} (a reflection, not a rotation): {data.tolist()}")
    return data


def euroc_camera_model(sensor: dict[str, Any], path: Path, rectified: bool = False) -> CameraModel:
    """The camera model of a EuRoC camera ``sensor.yaml`` (via a Jazzy ``CameraInfo``, as a bag would carry it) for
    raw images, or for already ``rectified`` ones (then its rectification coverage is not checked).

    ``camera_model`` must be ``pinhole``; ``distortion_model`` ``radial-tangential`` (k1 k2 p1 p2 [k3]) ->
    ``plumb_bob`` with k3 = 0 if absent; ``equidistant`` (k1..k4) stays; ``none`` (no coefficients, or all zero).
    ``R = I``, ``P = [K | 0]``.
    """
    from rosbags.typesys import Stores, get_typestore

    try:
        fx, fy, cx, cy = (float(v) for v in sensor["intrinsics"])
        width, height = (int(v) for v in sensor["resolution"])
    except (KeyError, TypeError, ValueError) as exc:
        raise NotEuRoCError(f"{path}: intrinsics/resolution missing or malformed ({exc})") from None
    if "camera_model" not in sensor:
        raise NotEuRoCError(f"{path}: camera_model missing (only 'pinhole' is supported)")
    if sensor["camera_model"] != "pinhole":
        raise NotEuRoCError(f"{path}: camera_model {sensor['camera_model']!r} is not supported (only 'pinhole')")
    if "distortion_model" not in sensor:
        raise NotEuRoCError(f"{path}: distortion_model missing (radial-tangential, equidistant or none)")
    model = str(sensor["distortion_model"])
    names = {"radial-tangential": "plumb_bob", "equidistant": "equidistant", "none": ""}
    if model not in names:
        raise NotEuRoCError(f"{path}: unsupported distortion_model {model!r} (known: {sorted(names)})")
    raw = sensor.get("distortion_coefficients")
    if raw is None and model != "none":
        raise NotEuRoCError(f"{path}: distortion_coefficients missing for distortion_model {model!r}")
    try:
        coeffs = [float(v) for v in (raw if raw is not None else [])]
    except (TypeError, ValueError) as exc:
        raise NotEuRoCError(f"{path}: distortion_coefficients is not a list of numbers: {raw!r} ({exc})") from None
    counts = DISTORTION_COEFFICIENTS.get(names[model])  # the CameraInfo model's: plumb_bob (4, 5), equidistant (4,)
    if counts is not None and len(coeffs) not in counts:
        raise NotEuRoCError(
            f"{path}: distortion_model {model!r} needs {' or '.join(map(str, counts))} distortion_coefficients, "
            f"got {len(coeffs)}: {coeffs}"
        )
    if model == "none":
        if any(c != 0.0 for c in coeffs):
            raise NotEuRoCError(f"{path}: distortion_model 'none' with non-zero distortion_coefficients {coeffs}")
        coeffs = []
    elif model == "radial-tangential":
        coeffs = (coeffs + [0.0])[:5]
    types = get_typestore(Stores.ROS2_JAZZY).types
    header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="cam0")
    roi = types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    info = types[CAMERA_INFO_TYPE](
        header=header,
        height=height,
        width=width,
        distortion_model=names[model],
        d=np.asarray(coeffs, dtype=np.float64),
        k=np.array([fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]),
        r=np.eye(3).reshape(-1),
        p=np.array([fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )
    try:
        return usable_camera_model(info, rectified)
    except MsgAdapterError as exc:
        raise NotEuRoCError(f"{path}: unusable camera calibration ({exc})") from None


class EuRoCRecording:
    """A EuRoC ASL folder: ``mav0/cam0/data.csv`` + ``data/*.png``, ``sensor.yaml``, optional ground truth csv."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.mav0 = path / "mav0" if (path / "mav0").is_dir() else path
        self.name = path.name if self.mav0 != path else path.parent.name
        self.skipped = SkipCounter()
        cam0 = self.mav0 / "cam0"
        if not (cam0 / "data.csv").is_file():
            raise NotEuRoCError(f"{path} is not a EuRoC ASL folder: {cam0 / 'data.csv'} not found")
        self.sensor_yaml = cam0 / "sensor.yaml"
        if not self.sensor_yaml.is_file():
            raise NotEuRoCError(f"{path}: {self.sensor_yaml} not found (intrinsics and T_BS come from it)")
        sensor = read_euroc_yaml(self.sensor_yaml)
        self.camera = euroc_camera_model(sensor, self.sensor_yaml)
        self.T_B_C = euroc_T_BS(sensor, self.sensor_yaml)
        self.images = self._image_list(cam0)

    @staticmethod
    def _image_list(cam0: Path) -> list[tuple[int, Path]]:
        """``(stamp_ns, png path)`` rows of ``cam0/data.csv``, sorted by stamp."""
        rows: list[tuple[int, Path]] = []
        with open(cam0 / "data.csv", encoding="utf-8") as f:
            for number, line in enumerate(f, start=1):
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                fields = [x.strip() for x in line.split(",")]
                try:
                    rows.append((int(fields[0]), cam0 / "data" / fields[1]))
                except (ValueError, IndexError):
                    raise NotEuRoCError(f"{cam0 / 'data.csv'}:{number}: expected 'timestamp_ns,filename', got {line!r}") from None
                if not INT64_MIN <= rows[-1][0] <= INT64_MAX:
                    raise NotEuRoCError(f"{cam0 / 'data.csv'}:{number}: timestamp {fields[0]} ns is out of the int64 range")
        return sorted(rows)

    @property
    def groundtruth_csv(self) -> Path:
        return self.mav0 / "state_groundtruth_estimate0" / "data.csv"

    def close(self) -> None:
        """Nothing to release (files are opened per frame)."""

    def __enter__(self) -> EuRoCRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def topics(self) -> list[TopicInfo]:
        """The folder's streams in topic form: ``/cam0/image_raw`` and, if present, the ground truth csv."""
        found = [TopicInfo("/cam0/image_raw", IMAGE_TYPE, len(self.images))]
        if self.groundtruth_csv.is_file():
            found.append(TopicInfo("state_groundtruth_estimate0/data.csv", "euroc/groundtruth_csv", -1))
        return found

    def frames(self) -> Iterator[RawFrame]:
        """Frames of ``cam0`` in stamp order; missing or unreadable PNGs are skipped and counted."""
        for stamp_ns, png in self.images:
            image = _png_mono8_or_bgr8(png)
            if image is None:
                self.skipped.add("missing or unreadable png")
            elif image.shape[:2] != (self.camera.height, self.camera.width):
                self.skipped.add("png of the wrong size")
            else:
                yield RawFrame(stamp_ns, image, self.camera, False)


def _png_mono8_or_bgr8(path: Path) -> Optional[npt.NDArray[np.uint8]]:
    """A PNG as uint8: (H, W) if gray (with or without alpha), else (H, W, 3) BGR (alpha dropped); 16-bit keeps
    the high byte, as the message adapters. None if unreadable."""
    pixels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if pixels is None or pixels.dtype not in (np.uint8, np.uint16):
        return None
    if pixels.dtype == np.uint16:
        pixels = (pixels >> 8).astype(np.uint8)
    if pixels.ndim == 3:
        pixels = pixels[:, :, 0] if pixels.shape[2] == 2 else pixels[:, :, :3]
    return np.ascontiguousarray(pixels)


def open_recording(path: Path) -> BagRecording | EuRoCRecording:
    """The recording at ``path``: a bag (file or ROS 2 folder) or a EuRoC ASL folder."""
    if not path.exists():
        raise RecordingError(f"input not found: {path}")
    if is_bag(path):
        return BagRecording(path)
    if path.is_dir():
        if is_euroc(path):
            return EuRoCRecording(path)
        raise NotEuRoCError(
            f"{path} is neither a ROS 2 bag folder (no metadata.yaml) nor a EuRoC ASL folder (no mav0/cam0/data.csv)"
        )
    raise RecordingError(f"{path}: unknown input kind (expected a .bag, .mcap, .db3, a ROS 2 bag folder or a EuRoC folder)")
