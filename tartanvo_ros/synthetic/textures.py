"""Procedural, tileable (periodic) grey textures and their mip-mapped atlas.

Every texture is a ``size x size`` float32 image in [0, 1] that wraps around at its borders, so a face
can repeat it. Kinds mix multi-scale noise, edges (tiles, planks, stripes), blobs and low-texture
surfaces. The atlas stores each texture at every mip level with a wrap-around border so that bilinear
sampling (``cv2.remap``) never bleeds between textures.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]

TEXTURE_KINDS = ("noise", "tiles", "planks", "blobs", "stripes", "low", "asphalt", "concrete")
PAD = 2
"""Wrap-around border (texels) around each texture in the atlas."""


def _band_filter(size: int, wavelength: float) -> npt.NDArray[np.float64]:
    """Log-Gaussian band-pass (rfft2 layout) around ``wavelength`` texels, normalised to unit output std."""
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.rfftfreq(size)[None, :]
    fr = np.sqrt(fx**2 + fy**2)
    filt = np.exp(-0.5 * (np.log(np.maximum(fr, 1e-9) * wavelength) / 0.5) ** 2)
    filt[0, 0] = 0.0
    return filt / np.sqrt(np.mean(filt**2))


def _filtered_noise(rng: np.random.Generator, size: int, filt: npt.NDArray[np.float64]) -> F32:
    """Periodic white noise shaped by ``filt`` (rfft2 layout), unit std."""
    out = np.fft.irfft2(np.fft.rfft2(rng.standard_normal((size, size))) * filt, s=(size, size))
    return (out / (out.std() + 1e-12)).astype(np.float32)


def _band_noise(rng: np.random.Generator, size: int, wavelength: float) -> F32:
    """Periodic noise with energy near ``wavelength`` texels, unit std."""
    return _filtered_noise(rng, size, _band_filter(size, wavelength))


def _fractal(rng: np.random.Generator, size: int, finest: float = 3.0) -> F32:
    """Multi-scale (1/f-like) periodic noise from ``finest`` texels up to the texture size, unit std."""
    filt = np.zeros((size, size // 2 + 1))
    wl, amp = finest, 0.35
    while wl < size / 1.5:
        filt += amp * _band_filter(size, wl)
        wl *= 2.0
        amp *= 1.35
    return _filtered_noise(rng, size, filt)


def _soft_step(x: F32, width: float) -> F32:
    """Smooth 0..1 step of ``width`` texels (anti-aliased edges)."""
    return np.clip(0.5 + x / width, 0.0, 1.0).astype(np.float32)


def _grid_lines(size: int, cells: int, width: float) -> F32:
    """Periodic 1-D line profile: 1 on grout lines of ``width`` texels between ``cells`` cells."""
    x = np.arange(size, dtype=np.float32)
    period = size / cells
    d = np.abs(((x + 0.5 * period) % period) - 0.5 * period)
    return _soft_step(width / 2.0 - d, 1.5)


def _blobs(rng: np.random.Generator, size: int, count: int) -> F32:
    """Sum of periodic (wrap-around) soft discs of random radius and sign."""
    out = np.zeros((size, size), np.float32)
    for _ in range(count):
        cx, cy = rng.uniform(0, size, 2)
        r = rng.uniform(0.03, 0.12) * size
        sign = rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.0)
        half = int(np.ceil(r)) + 2
        xs = np.arange(int(cx) - half, int(cx) + half + 1)
        ys = np.arange(int(cy) - half, int(cy) + half + 1)
        d = np.sqrt((xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2).astype(np.float32)
        out[np.ix_(ys % size, xs % size)] += np.float32(sign) * _soft_step(np.float32(r) - d, 2.0)
    return out


def make_texture(rng: np.random.Generator, kind: str, size: int = 256) -> F32:
    """One tileable texture of ``kind`` (see ``TEXTURE_KINDS``), float32 in [0, 1]."""
    if kind not in TEXTURE_KINDS:
        raise ValueError(f"unknown texture kind {kind!r}; expected one of {TEXTURE_KINDS}")
    noise = _fractal(rng, size)
    img: npt.NDArray[np.floating]
    if kind == "noise":
        img = 0.5 + 0.16 * noise
    elif kind == "tiles":
        cells = int(rng.choice([4, 8]))
        lines = np.maximum(_grid_lines(size, cells, 3.0)[None, :], _grid_lines(size, cells, 3.0)[:, None])
        per_cell = rng.uniform(-0.12, 0.12, (cells, cells)).repeat(size // cells, 0).repeat(size // cells, 1)
        img = 0.55 + per_cell + 0.05 * noise - 0.3 * lines
    elif kind == "planks":
        rows = int(rng.choice([4, 8]))
        lines = _grid_lines(size, rows, 2.5)[:, None]
        per_row = rng.uniform(-0.15, 0.15, rows).repeat(size // rows)[:, None]
        grain = np.tile(np.asarray(cv2.resize(_band_noise(rng, size, 24.0), (size, size // 8)), np.float32), (8, 1))
        img = 0.5 + per_row + 0.08 * noise + 0.06 * grain - 0.25 * lines
    elif kind == "blobs":
        img = 0.5 + 0.18 * _blobs(rng, size, 40) + 0.08 * noise
    elif kind == "stripes":
        x = np.arange(size, dtype=np.float32)
        n = int(rng.choice([2, 4, 8]))
        prof = _soft_step(np.sin(2 * np.pi * n * x / size).astype(np.float32), 0.3)
        img = 0.35 + 0.3 * prof[None, :] + 0.07 * noise
    elif kind == "low":
        img = 0.6 + 0.03 * _band_noise(rng, size, size / 4.0)
    elif kind == "asphalt":
        img = 0.4 + 0.06 * noise + 0.1 * _band_noise(rng, size, 3.0)
    else:  # concrete
        img = 0.55 + 0.08 * noise + 0.12 * _blobs(rng, size, 12)
    return np.clip(img, 0.02, 0.98).astype(np.float32)


@dataclass
class TextureAtlas:
    """Mip-mapped atlas of tileable textures in one float32 image.

    Mip level ``l`` (``size >> l`` texels) occupies columns ``x_offset[l] ..`` and texture ``i`` the rows
    ``i * (size_l + 2 PAD) ..``, each with a ``PAD``-texel wrap-around border, so bilinear sampling
    (``cv2.remap``) never bleeds between textures.
    """

    size: int
    count: int
    image: F32
    x_offset: npt.NDArray[np.float32]
    row_pitch: npt.NDArray[np.float32]
    scale: npt.NDArray[np.float32]

    @classmethod
    def build(cls, textures: list[F32], n_levels: int = 6) -> TextureAtlas:
        """Atlas of equally sized square textures with ``n_levels`` mip levels (2x2 box filter)."""
        if not textures:
            raise ValueError("TextureAtlas needs at least one texture")
        size = textures[0].shape[0]
        if any(t.shape != (size, size) for t in textures):
            raise ValueError("all textures must be square and of the same size")
        if size >> (n_levels - 1) < 4:
            raise ValueError(f"{n_levels} mip levels are too many for {size}-texel textures")
        height = len(textures) * (size + 2 * PAD)
        columns = []
        current = [t.astype(np.float32) for t in textures]
        for lvl in range(n_levels):
            s = size >> lvl
            col = np.concatenate([np.pad(t, PAD, mode="wrap") for t in current], axis=0)
            columns.append(np.pad(col, ((0, height - col.shape[0]), (0, 0)), mode="edge"))
            if lvl + 1 < n_levels:
                current = [t.reshape(s // 2, 2, s // 2, 2).mean(axis=(1, 3)) for t in current]
        widths = [c.shape[1] for c in columns]
        return cls(
            size=size,
            count=len(textures),
            image=np.ascontiguousarray(np.concatenate(columns, axis=1)),
            x_offset=np.cumsum([0] + widths[:-1]).astype(np.float32),
            row_pitch=np.array([(size >> lvl) + 2 * PAD for lvl in range(n_levels)], np.float32),
            scale=np.array([1.0 / (1 << lvl) for lvl in range(n_levels)], np.float32),
        )

    @property
    def n_levels(self) -> int:
        """Number of mip levels."""
        return len(self.scale)

    def sample(self, tex_id: F32, u: F32, v: F32, lod: F32) -> F32:
        """Trilinear sample of textures ``tex_id`` (float32 indices) at level-0 texel coords (wrapped), ``lod`` in levels."""
        size = np.float32(self.size)
        pad = np.float32(PAD)
        uu = u - np.floor(u * np.float32(1.0 / self.size)) * size + np.float32(0.5)
        vv = v - np.floor(v * np.float32(1.0 / self.size)) * size + np.float32(0.5)
        lod = np.minimum(np.maximum(lod, np.float32(0.0)), np.float32(self.n_levels - 1))
        lo = np.floor(lod)
        frac = lod - lo
        # level l: scale 2^-l, column offset sum_{j<l} (size 2^-j + 2 PAD), row pitch size 2^-l + 2 PAD
        sc = np.exp2(-lo)
        x_off = size * (np.float32(2.0) - np.float32(2.0) * sc) + np.float32(2 * PAD) * lo
        out = None
        for _ in range(2):
            mx = uu * sc + (x_off + (pad - np.float32(0.5)))
            my = vv * sc + (tex_id * (size * sc + np.float32(2 * PAD)) + (pad - np.float32(0.5)))
            sampled = cv2.remap(self.image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            if out is None:
                out = sampled
                x_off = x_off + size * sc + np.float32(2 * PAD)
                sc = sc * np.float32(0.5)
            else:
                out = out + frac * (sampled - out)
        return np.asarray(out, dtype=np.float32)
