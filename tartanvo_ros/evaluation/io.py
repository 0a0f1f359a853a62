"""Trajectory file formats (TUM, KITTI, EuRoC ground truth csv) and atomic writes; no maths here.

- TUM: one pose a line, ``t x y z qx qy qz qw`` (t in seconds, quaternion ``quat_xyzw``), ``#`` comments.
- KITTI: one pose a line, 12 numbers, the row-major upper 3x4 of ``T_w_c``; stamps come from a separate
  times file (one time in seconds a line, as KITTI's ``times.txt``) or from a frame rate and start time.
- EuRoC ``state_groundtruth_estimate0/data.csv``: ``timestamp [ns], p_RS_R x y z [m], q_RS w x y z, ...``
  (quaternion in **wxyz** order; further columns, velocities and biases, are ignored).

Seconds are parsed as decimals, so stamps keep full nanosecond precision; they are written as
``<seconds>.<9 digits>``. Every writer replaces its file atomically (temp file in the same directory,
then ``os.replace``), so a reader never sees a half-written file; ``replace_folder`` does the same for a folder.
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from tartanvo_ros.evaluation.errors import StampRangeError
from tartanvo_ros.evaluation.trajectory import Trajectory

PathLike = str | os.PathLike[str]

INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1
"""Stamps are int64 nanoseconds: about +-292 years around 1970 (+-9.2e9 s)."""

NANOSECONDS_LIKE_S = Decimal("1e15")
"""A time "in seconds" larger than this (31 million years), yet a valid int64, is most likely in nanoseconds."""


def atomic_write_bytes(path: PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: temp file in the same directory, fsync, ``os.replace``.

    The file gets the usual permissions (0o666 minus the umask), as a plain ``open`` would give it.
    """
    target = Path(path)
    tmp = target.with_name(f".{target.name}.{secrets.token_hex(8)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def replace_folder(stage: Path, out: Path) -> None:
    """Rename the finished folder ``stage`` to ``out`` (same parent); an existing ``out`` is moved aside first, deleted
    after the rename, and put back if the rename fails or is interrupted (``KeyboardInterrupt`` included)."""
    if not out.exists():
        os.replace(stage, out)
        return
    old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
    previous = old / "previous"
    try:
        os.replace(out, previous)
        os.replace(stage, out)
    except BaseException:
        if previous.exists() and not out.exists():
            os.replace(previous, out)  # if this fails too, ``old`` keeps the previous folder
        shutil.rmtree(old, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)


def atomic_write_text(path: PathLike, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path: PathLike, data: Mapping[str, Any]) -> None:
    """Write a JSON-safe mapping (e.g. a metrics dict) atomically, indented, keys in insertion order."""
    atomic_write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def seconds_to_ns(text: str) -> int:
    """Parse a decimal seconds string (``"1403715524.912143104"``, ``"1.4e9"``) to integer nanoseconds, rounded.

    Raises :class:`StampRangeError` (a ``ValueError``) for a time outside the int64 nanosecond range.
    """
    try:
        seconds = Decimal(text)
    except InvalidOperation as exc:
        raise ValueError(f"not a time in seconds: {text!r}") from exc
    if not seconds.is_finite():
        raise ValueError(f"time is not finite: {text!r}")
    if abs(seconds) > Decimal(INT64_MAX) / 1_000_000_000:  # checked first: huge exponents need no multiplication
        as_ns = NANOSECONDS_LIKE_S < abs(seconds) <= INT64_MAX
        hint = "it looks like nanoseconds, but times here are in seconds" if as_ns else "times here are in seconds"
        raise StampRangeError(f"time {text} s is out of range (int64 nanoseconds hold +-{INT64_MAX / 1e9:.3g} s); {hint}")
    return int((seconds * 1_000_000_000).to_integral_value())


def ns_to_seconds_str(stamp_ns: int) -> str:
    """Format integer nanoseconds as exact decimal seconds ``"<s>.<9 digits>"`` (negative allowed)."""
    sign = "-" if stamp_ns < 0 else ""
    sec, nsec = divmod(abs(int(stamp_ns)), 1_000_000_000)
    return f"{sign}{sec}.{nsec:09d}"


def _data_lines(path: PathLike, comment: str = "#") -> Iterator[tuple[int, str]]:
    """Yield ``(line number, stripped line)`` of the non-blank, non-comment lines of a text file."""
    with open(path, encoding="utf-8") as f:
        for number, raw in enumerate(f, start=1):
            line = raw.strip()
            if line and not line.startswith(comment):
                yield number, line


def _stamp_ns(text: str, path: PathLike, number: int) -> int:
    """:func:`seconds_to_ns` with the file and line in the error (same error type)."""
    try:
        return seconds_to_ns(text)
    except ValueError as exc:
        raise type(exc)(f"{path}:{number}: {exc}") from exc


def _floats(fields: list[str], path: PathLike, number: int) -> list[float]:
    """Parse fields as floats, with the file and line in the error."""
    try:
        return [float(x) for x in fields]
    except ValueError as exc:
        raise ValueError(f"{path}:{number}: {exc}") from exc


def read_tum(path: PathLike) -> Trajectory:
    """Read a TUM trajectory file (``t x y z qx qy qz qw`` a line, t in seconds)."""
    stamps: list[int] = []
    rows: list[list[float]] = []
    for number, line in _data_lines(path):
        fields = line.replace(",", " ").split()
        if len(fields) != 8:
            raise ValueError(f"{path}:{number}: expected 8 columns 't x y z qx qy qz qw', got {len(fields)}")
        stamps.append(_stamp_ns(fields[0], path, number))
        rows.append(_floats(fields[1:], path, number))
    data = np.array(rows, dtype=np.float64).reshape(-1, 7)
    return Trajectory.from_positions_quats(np.array(stamps, dtype=np.int64), data[:, :3], data[:, 3:])


def format_tum(trajectory: Trajectory) -> str:
    """TUM text of a trajectory: exact ns stamps, positions and ``quat_xyzw`` with 17 significant digits."""
    lines = [
        ns_to_seconds_str(int(t)) + " " + " ".join(f"{v:.17g}" for v in (*p, *q))
        for t, p, q in zip(trajectory.stamps_ns, trajectory.positions, trajectory.quat_xyzw)
    ]
    return "".join(line + "\n" for line in lines)


def write_tum(path: PathLike, trajectory: Trajectory) -> None:
    """Write a trajectory as a TUM file, atomically."""
    atomic_write_text(path, format_tum(trajectory))


def read_kitti_times(path: PathLike) -> npt.NDArray[np.int64]:
    """Read a KITTI ``times.txt`` (one time in seconds a line) as int64 nanoseconds."""
    return np.array([_stamp_ns(line.split()[0], path, number) for number, line in _data_lines(path)], dtype=np.int64)


def kitti_stamps(count: int, rate_hz: float, start_ns: int = 0) -> npt.NDArray[np.int64]:
    """Stamps (ns) of ``count`` frames at ``rate_hz`` starting at ``start_ns``: ``start + round(i * 1e9 / rate)``."""
    if not rate_hz > 0.0:
        raise ValueError(f"rate_hz must be positive, got {rate_hz}")
    return start_ns + np.round(np.arange(count) * (1e9 / rate_hz)).astype(np.int64)


def read_kitti(
    path: PathLike,
    *,
    times_path: PathLike | None = None,
    rate_hz: float | None = None,
    start_ns: int = 0,
) -> Trajectory:
    """Read a KITTI pose file (12 numbers a line, row-major 3x4 ``T_w_c``).

    Stamps come from ``times_path`` (KITTI ``times.txt``) or, failing that, from ``rate_hz`` and
    ``start_ns``; exactly one of ``times_path`` and ``rate_hz`` must be given.
    """
    if (times_path is None) == (rate_hz is None):
        raise ValueError("read_kitti needs exactly one of times_path and rate_hz")
    rows = []
    for number, line in _data_lines(path):
        fields = line.split()
        if len(fields) != 12:
            raise ValueError(f"{path}:{number}: expected 12 numbers (row-major 3x4 T_w_c), got {len(fields)}")
        rows.append(_floats(fields, path, number))
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :] = np.array(rows, dtype=np.float64).reshape(-1, 3, 4)
    if times_path is not None:
        stamps = read_kitti_times(times_path)
        if stamps.shape[0] != poses.shape[0]:
            raise ValueError(f"{times_path} has {stamps.shape[0]} times but {path} has {poses.shape[0]} poses")
    elif rate_hz is not None:
        stamps = kitti_stamps(poses.shape[0], rate_hz, start_ns)
    return Trajectory(stamps, poses)


def write_kitti(path: PathLike, trajectory: Trajectory, *, times_path: PathLike | None = None) -> None:
    """Write the 3x4 poses as a KITTI file (17 significant digits) and, optionally, the stamps as a times file."""
    text = "".join(" ".join(f"{v:.17g}" for v in t[:3, :].reshape(-1)) + "\n" for t in trajectory.poses)
    atomic_write_text(path, text)
    if times_path is not None:
        atomic_write_text(times_path, "".join(ns_to_seconds_str(int(t)) + "\n" for t in trajectory.stamps_ns))


def read_euroc_groundtruth(path: PathLike) -> Trajectory:
    """Read EuRoC ``state_groundtruth_estimate0/data.csv`` (ns, p xyz, q **wxyz**, ...) as a body trajectory."""
    stamps: list[int] = []
    rows: list[list[float]] = []
    for number, line in _data_lines(path):
        fields = [x.strip() for x in line.split(",")]
        if len(fields) < 8:
            raise ValueError(f"{path}:{number}: expected >= 8 columns 'ns, px, py, pz, qw, qx, qy, qz', got {len(fields)}")
        try:
            stamp = int(fields[0])
        except ValueError as exc:
            raise ValueError(f"{path}:{number}: timestamp {fields[0]!r} is not integer nanoseconds") from exc
        if not INT64_MIN <= stamp <= INT64_MAX:
            raise StampRangeError(f"{path}:{number}: timestamp {fields[0]} ns is out of range (int64 nanoseconds)")
        stamps.append(stamp)
        rows.append(_floats(fields[1:8], path, number))
    data = np.array(rows, dtype=np.float64).reshape(-1, 7)
    quat_wxyz = data[:, 3:]
    quat_xyzw = quat_wxyz[:, [1, 2, 3, 0]]
    return Trajectory.from_positions_quats(np.array(stamps, dtype=np.int64), data[:, :3], quat_xyzw)
