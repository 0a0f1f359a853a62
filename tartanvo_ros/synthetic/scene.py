"""Textured scenes made of axis-aligned boxes: rooms, a loop corridor and an outdoor street.

World frame: z up (like EuRoC's Vicon/Leica frame and REP-103 ``world``/``map``), metres.
Every scene has exactly one enclosing box seen from the inside (room walls, floor and ceiling, or
for the outdoor scene the ground plane and far-away walls) and any number of obstacle boxes seen
from the outside (furniture, pillars, buildings). Face ``f`` of a box is ``2 * axis + side`` with
``side = 1`` for the face at the box's upper bound on that axis.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from .textures import TEXTURE_KINDS, TextureAtlas, make_texture

FloatArray = npt.NDArray[np.float64]

SCENE_KINDS = ("room", "corridor", "outdoor")


@dataclass(frozen=True)
class FaceStyle:
    """Appearance of one box face: texture index, metres per texel, texel offset, brightness, BGR tint."""

    texture: int
    texel_m: float
    offset: tuple[float, float] = (0.0, 0.0)
    brightness: float = 1.0
    tint_bgr: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Box:
    """Axis-aligned box ``[lo, hi]`` (world, metres); ``inside`` for the enclosing room seen from within."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    faces: tuple[FaceStyle, ...]
    inside: bool = False

    def __post_init__(self) -> None:
        if not all(h > lo for lo, h in zip(self.lo, self.hi)):
            raise ValueError(f"box must have hi > lo on every axis, got lo={self.lo}, hi={self.hi}")
        if len(self.faces) != 6:
            raise ValueError(f"a box needs 6 face styles, got {len(self.faces)}")

    def distance(self, p: npt.ArrayLike) -> float:
        """Euclidean distance (m) from point ``p`` to the box surface (inside: to the nearest wall)."""
        q = np.asarray(p, dtype=np.float64)
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        if self.inside:
            return float(np.min(np.minimum(q - lo, hi - q)))
        d = np.maximum(np.maximum(lo - q, q - hi), 0.0)
        return float(np.linalg.norm(d))


@dataclass
class Scene:
    """Boxes (``boxes[0]`` encloses everything), their texture atlas and a path for trajectories.

    ``path_xy`` is a closed or open polyline (N, 2) through free space (metres) and ``path_closed``
    tells which; ``free_lo``/``free_hi`` bound a region free of obstacles (for MAV-like motion).
    """

    kind: str
    boxes: list[Box]
    atlas: TextureAtlas
    free_lo: tuple[float, float, float]
    free_hi: tuple[float, float, float]
    path_xy: FloatArray
    path_closed: bool
    eye_height: float
    face_table: dict[str, npt.NDArray] = field(init=False)

    def __post_init__(self) -> None:
        if not self.boxes or not self.boxes[0].inside or any(b.inside for b in self.boxes[1:]):
            raise ValueError("boxes[0] must be the single enclosing box (inside=True)")
        styles = [f for b in self.boxes for f in b.faces]
        if len(styles) > np.iinfo(np.int16).max:
            raise ValueError(f"{len(self.boxes)} boxes are too many: face ids must fit in int16")
        self.face_table = {
            "texture": np.array([s.texture for s in styles], np.float32),
            "axis": np.array([(i % 6) // 2 for i in range(len(styles))], np.int8),
            "inv_texel": np.array([1.0 / s.texel_m for s in styles], np.float32),
            "texel_m": np.array([s.texel_m for s in styles], np.float32),
            "off_u": np.array([s.offset[0] for s in styles], np.float32),
            "off_v": np.array([s.offset[1] for s in styles], np.float32),
            "brightness": np.array([s.brightness for s in styles], np.float32),
            "tint": np.array([s.tint_bgr for s in styles], np.float32),
        }

    def clearance(self, p: npt.ArrayLike) -> float:
        """Distance (m) from ``p`` to the nearest surface; negative inside an obstacle or outside the room."""
        q = np.asarray(p, dtype=np.float64)
        room = self.boxes[0]
        d = room.distance(q)
        for b in self.boxes[1:]:
            lo, hi = np.asarray(b.lo), np.asarray(b.hi)
            if np.all(q > lo) and np.all(q < hi):
                return -1.0
            d = min(d, b.distance(q))
        return d


class _Builder:
    """Collects textures and boxes with random styles from one RNG."""

    def __init__(self, rng: np.random.Generator, texture_size: int) -> None:
        self.rng = rng
        self.textures: list[npt.NDArray[np.float32]] = []
        self.by_kind: dict[str, list[int]] = {}
        for kind in TEXTURE_KINDS:
            n = 1 if kind == "low" else 2
            for _ in range(n):
                self.by_kind.setdefault(kind, []).append(len(self.textures))
                self.textures.append(make_texture(rng, kind, texture_size))
        self.boxes: list[Box] = []
        self.texture_size = texture_size

    def style(self, kinds: tuple[str, ...], tile_m: tuple[float, float], bright: tuple[float, float] = (0.7, 1.2)) -> FaceStyle:
        """Random face style: a texture of one of ``kinds`` repeating every ``tile_m`` metres."""
        rng = self.rng
        kind = str(rng.choice(kinds))
        tex = int(rng.choice(self.by_kind[kind]))
        tile = float(rng.uniform(*tile_m))
        tint = tuple(float(c) for c in np.clip(1.0 + rng.normal(0.0, 0.15, 3), 0.6, 1.3))
        return FaceStyle(
            texture=tex,
            texel_m=tile / self.texture_size,
            offset=(float(rng.uniform(0, self.texture_size)), float(rng.uniform(0, self.texture_size))),
            brightness=float(rng.uniform(*bright)),
            tint_bgr=(tint[0], tint[1], tint[2]),
        )

    def add(self, lo: npt.ArrayLike, hi: npt.ArrayLike, kinds: tuple[str, ...], tile_m: tuple[float, float],
            inside: bool = False, faces: list[FaceStyle] | None = None) -> None:
        """Add a box with six random face styles (or the given ones)."""
        styles = faces if faces is not None else [self.style(kinds, tile_m) for _ in range(6)]
        lo_t = tuple(float(x) for x in np.asarray(lo, dtype=np.float64))
        hi_t = tuple(float(x) for x in np.asarray(hi, dtype=np.float64))
        self.boxes.append(Box(lo_t, hi_t, tuple(styles), inside))  # type: ignore[arg-type]

    def atlas(self) -> TextureAtlas:
        return TextureAtlas.build(self.textures)


WALL_KINDS = ("noise", "tiles", "blobs", "stripes", "concrete", "planks")
FURNITURE_KINDS = ("planks", "noise", "blobs", "stripes", "tiles", "concrete", "low")


def _room(b: _Builder) -> dict:
    """10 x 8 x 3.5 m room (like the EuRoC Vicon room) with furniture along the walls and pillars."""
    rng = b.rng
    sx, sy, sz = 10.0, 8.0, 3.5
    wall = [b.style(WALL_KINDS, (1.5, 3.0)) for _ in range(4)]
    floor = b.style(("tiles", "planks", "concrete"), (1.5, 3.0))
    ceiling = b.style(("low", "tiles", "noise"), (2.0, 4.0))
    b.add((0, 0, 0), (sx, sy, sz), (), (1, 1), inside=True, faces=[wall[0], wall[1], wall[2], wall[3], floor, ceiling])
    # furniture-like blocks along the walls
    for _ in range(10):
        side = int(rng.integers(4))
        w, d, h = rng.uniform(0.6, 2.0), rng.uniform(0.4, 1.0), rng.uniform(0.4, 2.2)
        if side < 2:
            x = rng.uniform(0.2, sx - w - 0.2)
            y = 0.05 if side == 0 else sy - d - 0.05
            b.add((x, y, 0), (x + w, y + d, h), FURNITURE_KINDS, (0.5, 1.5))
        else:
            y = rng.uniform(0.2, sy - w - 0.2)
            x = 0.05 if side == 2 else sx - d - 0.05
            b.add((x, y, 0), (x + d, y + w, h), FURNITURE_KINDS, (0.5, 1.5))
    # pillars and boxes on the floor, outside the central free region
    for x, y in ((2.0, 2.0), (8.0, 2.0), (2.0, 6.0), (8.0, 6.0)):
        x += rng.uniform(-0.3, 0.3)
        y += rng.uniform(-0.3, 0.3)
        if rng.uniform() < 0.5:
            b.add((x - 0.2, y - 0.2, 0), (x + 0.2, y + 0.2, sz), WALL_KINDS, (0.8, 1.5))
        else:
            s = rng.uniform(0.3, 0.6)
            b.add((x - s, y - s, 0), (x + s, y + s, rng.uniform(0.4, 1.2)), FURNITURE_KINDS, (0.5, 1.2))
    # a hanging block (like a lamp/duct) to break the ceiling
    b.add((4.0, 3.5, sz - 0.4), (6.0, 4.5, sz), FURNITURE_KINDS, (0.5, 1.0))
    path = np.array([[3.0, 3.0], [7.0, 3.0], [7.0, 5.0], [3.0, 5.0]])
    return dict(free_lo=(3.0, 2.8, 0.6), free_hi=(7.0, 5.2, 2.6), path_xy=path, path_closed=True, eye_height=1.5)


def _corridor(b: _Builder) -> dict:
    """Loop corridor 2 m wide around a 16 x 10 m block, 3 m high, with door recesses and low-texture walls."""
    rng = b.rng
    sx, sy, sz, w = 20.0, 14.0, 3.0, 2.0
    walls = [b.style(("low", "concrete", "noise", "tiles"), (1.5, 3.0)) for _ in range(4)]
    floor = b.style(("tiles", "concrete"), (1.0, 2.0))
    ceiling = b.style(("low", "tiles"), (2.0, 3.0))
    b.add((0, 0, 0), (sx, sy, sz), (), (1, 1), inside=True, faces=[walls[0], walls[1], walls[2], walls[3], floor, ceiling])
    block_faces = [b.style(("low", "concrete", "noise", "stripes"), (1.5, 3.0)) for _ in range(6)]
    b.add((w, w, 0), (sx - w, sy - w, sz), (), (1, 1), faces=block_faces)
    # doors / posters: thin slabs on the walls, and a few boxes in the corridor corners
    for _ in range(14):
        along_x = rng.uniform() < 0.6
        t = 0.06
        if along_x:
            x = rng.uniform(1.0, sx - 2.0)
            y_wall = float(rng.choice([0.0, w - t, sy - w, sy - t]))
            b.add((x, y_wall, 0.0), (x + rng.uniform(0.8, 1.2), y_wall + t, rng.uniform(1.0, 2.2)), FURNITURE_KINDS, (0.3, 0.8))
        else:
            y = rng.uniform(1.0, sy - 2.0)
            x_wall = float(rng.choice([0.0, w - t, sx - w, sx - t]))
            b.add((x_wall, y, 0.0), (x_wall + t, y + rng.uniform(0.8, 1.2), rng.uniform(1.0, 2.2)), FURNITURE_KINDS, (0.3, 0.8))
    for cx, cy in ((0.35, 0.35), (sx - 0.35, sy - 0.35)):
        b.add((cx - 0.3, cy - 0.3, 0), (cx + 0.3, cy + 0.3, 1.0), FURNITURE_KINDS, (0.4, 0.8))
    m = w / 2.0
    path = np.array([[m, m], [sx - m, m], [sx - m, sy - m], [m, sy - m]])
    return dict(free_lo=(0.6, 0.6, 0.6), free_hi=(sx - 0.6, 1.4, 2.4), path_xy=path, path_closed=True, eye_height=1.5)


def _outdoor(b: _Builder) -> dict:
    """Street 400 m long along x: ground plane, buildings on both sides, parked blocks, far walls."""
    rng = b.rng
    length, half_w = 400.0, 60.0
    ground = b.style(("asphalt",), (3.0, 5.0))
    far = [b.style(("noise", "concrete"), (30.0, 60.0), (0.8, 1.1)) for _ in range(4)]
    sky = FaceStyle(b.by_kind["low"][0], 200.0 / b.texture_size, brightness=1.5)
    b.add((-20.0, -half_w, 0.0), (length + 20.0, half_w, 40.0), (), (1, 1), inside=True,
          faces=[far[0], far[1], far[2], far[3], ground, sky])
    x = 0.0
    while x < length:
        for sign in (-1.0, 1.0):
            depth = rng.uniform(6.0, 15.0)
            wdt = rng.uniform(6.0, 20.0)
            y0 = sign * rng.uniform(9.0, 13.0)
            y_lo, y_hi = (y0, y0 + depth) if sign > 0 else (y0 - depth, y0)
            b.add((x, y_lo, 0.0), (x + wdt, y_hi, rng.uniform(4.0, 25.0)), WALL_KINDS, (2.0, 6.0))
        x += rng.uniform(8.0, 24.0)
    for _ in range(30):  # parked cars / street furniture on the kerbs
        px = rng.uniform(0.0, length)
        side = float(rng.choice([-1.0, 1.0]))
        py = side * rng.uniform(5.5, 7.5)
        b.add((px, py - 0.9, 0.0), (px + rng.uniform(3.5, 4.8), py + 0.9, rng.uniform(1.3, 1.9)), FURNITURE_KINDS, (1.0, 2.5))
    xs = np.linspace(0.0, length, 81)
    path = np.stack([xs, 1.5 * np.sin(xs / 40.0)], axis=1)
    return dict(free_lo=(0.0, -3.0, 1.0), free_hi=(length, 3.0, 3.0), path_xy=path, path_closed=False, eye_height=1.65)


def build_scene(kind: str, seed: int, texture_size: int = 256) -> Scene:
    """Deterministic scene of ``kind`` (``room``, ``corridor`` or ``outdoor``) from ``seed``."""
    if kind not in SCENE_KINDS:
        raise ValueError(f"unknown scene kind {kind!r}; expected one of {SCENE_KINDS}")
    b = _Builder(np.random.default_rng(seed), texture_size)
    info = {"room": _room, "corridor": _corridor, "outdoor": _outdoor}[kind](b)
    return Scene(kind=kind, boxes=b.boxes, atlas=b.atlas(), **info)
