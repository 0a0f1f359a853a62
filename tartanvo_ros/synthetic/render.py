"""Vectorised (numpy) ray casting of box scenes, with per-pixel depth and photometric effects.

``Renderer.render(T_world_cam)`` casts one ray per pixel centre (rays from the undistorted pixel
grid of the camera, so distorted cameras are rendered exactly), intersects it analytically with
the axis-aligned boxes (screen-space bounding rectangles cull most box/pixel pairs) and samples the
hit face's texture with trilinear mip-mapping. Depth is the Z coordinate (metres) of the hit point
in the optical frame of the camera. Poses are ``T_world_cam`` with ``cam`` the ROS optical frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .camera import CameraSpec
from .scene import Scene

F32 = npt.NDArray[np.float32]
FloatArray = npt.NDArray[np.float64]

NEAR_M = 0.05
"""Near plane (optical Z, metres): box parts closer than this are clipped away for culling."""

_BOX_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]


def _clip_box_near(corners_cam: FloatArray, near: float) -> FloatArray:
    """Vertices of (box intersected with Z >= near): the corners in front plus edge/plane crossings."""
    z = corners_cam[:, 2]
    pts = [corners_cam[z >= near]]
    for a, b in _BOX_EDGES:
        za, zb = z[a], z[b]
        if (za - near) * (zb - near) < 0:
            s = (near - za) / (zb - za)
            pts.append((corners_cam[a] + s * (corners_cam[b] - corners_cam[a]))[None])
    return np.concatenate(pts, axis=0)


@dataclass(frozen=True)
class Photometric:
    """Sensor model: gain (exposure), read/shot noise (fraction of full scale), vignetting, gamma.

    ``vignetting`` is the relative darkening at the image corner (``1 - a r^2`` with r = 1 there).
    """

    gain: float = 1.0
    read_noise: float = 0.006
    shot_noise: float = 0.01
    vignetting: float = 0.25
    gamma: float = 1.0


@dataclass
class RenderResult:
    """Radiance (H, W) float32 in [0, ~1.5], depth (H, W) float32 metres (optical Z), face id (H, W) int16."""

    radiance: F32
    depth: F32
    face: npt.NDArray[np.int16]


class Renderer:
    """Ray caster for one scene and one camera (rays and vignetting precomputed)."""

    def __init__(self, scene: Scene, camera: CameraSpec) -> None:
        self.scene = scene
        self.camera = camera
        rays = camera.pixel_rays
        self._rx = np.ascontiguousarray(rays[..., 0], dtype=np.float32)
        self._ry = np.ascontiguousarray(rays[..., 1], dtype=np.float32)
        ray_norm = np.sqrt(self._rx**2 + self._ry**2 + 1.0)
        # footprint = t |ray| / f / cos(incidence), cos = |d_n| / |ray|, clamped at 0.25 (grazing angles)
        self._footprint_k = (ray_norm**2 / np.sqrt(camera.fx * camera.fy)).astype(np.float32)
        self._min_cos_norm = (0.25 * ray_norm).astype(np.float32)
        self._x_range = (float(self._rx.min()), float(self._rx.max()))
        self._y_range = (float(self._ry.min()), float(self._ry.max()))
        self._lo = np.array([b.lo for b in scene.boxes], np.float64)
        self._hi = np.array([b.hi for b in scene.boxes], np.float64)
        self._corners = np.array(
            [[[(lo, hi)[i >> 2 & 1][0], (lo, hi)[i >> 1 & 1][1], (lo, hi)[i & 1][2]] for i in range(8)]
             for lo, hi in zip(self._lo, self._hi)]
        )  # (B, 8, 3)
        v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float32)
        r2 = ((u - camera.cx) ** 2 + (v - camera.cy) ** 2) / (camera.cx**2 + camera.cy**2)
        self._r2 = r2.astype(np.float32)

    # ------------------------------------------------------------------ geometry
    def _pixel_rects(self, corners_cam: FloatArray) -> list[tuple[int, int, int, int] | None]:
        """Pixel rectangles (r0, r1, c0, c1) containing each box's image (None: not visible), boxes (B, 8, 3)."""
        cam = self.camera
        n = len(corners_cam)
        z = corners_cam[..., 2]
        lo_xy = np.full((n, 2), np.inf)
        hi_xy = np.full((n, 2), -np.inf)
        front = np.all(z >= NEAR_M, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = corners_cam[..., :2] / z[..., None]
        lo_xy[front] = xy[front].min(axis=1)
        hi_xy[front] = xy[front].max(axis=1)
        for b in np.nonzero(~front & np.any(z >= NEAR_M, axis=1))[0]:  # boxes cut by the near plane
            clipped = _clip_box_near(corners_cam[b], NEAR_M)
            cxy = clipped[:, :2] / clipped[:, 2:3]
            lo_xy[b], hi_xy[b] = cxy.min(axis=0), cxy.max(axis=0)
        x0 = np.maximum(lo_xy[:, 0], self._x_range[0])
        x1 = np.minimum(hi_xy[:, 0], self._x_range[1])
        y0 = np.maximum(lo_xy[:, 1], self._y_range[0])
        y1 = np.minimum(hi_xy[:, 1], self._y_range[1])
        seen = (x0 <= x1) & (y0 <= y1)
        rects: list[tuple[int, int, int, int] | None] = [None] * n
        if not seen.any():
            return rects
        x0, x1, y0, y1 = x0[seen], x1[seen], y0[seen], y1[seen]
        if cam.is_distorted:
            # the image of the clipped normalised rectangle is bounded by the image of its border
            s = np.linspace(0.0, 1.0, 17)[None, :]
            bx = np.concatenate([x0[:, None] + (x1 - x0)[:, None] * s, np.repeat(x1[:, None], 17, 1),
                                 x1[:, None] - (x1 - x0)[:, None] * s, np.repeat(x0[:, None], 17, 1)], axis=1)
            by = np.concatenate([np.repeat(y0[:, None], 17, 1), y0[:, None] + (y1 - y0)[:, None] * s,
                                 np.repeat(y1[:, None], 17, 1), y1[:, None] - (y1 - y0)[:, None] * s], axis=1)
            xd, yd = cam.distort(bx, by)
            pu, pv = cam.fx * xd + cam.cx, cam.fy * yd + cam.cy
        else:
            pu = cam.fx * np.stack([x0, x1], axis=1) + cam.cx
            pv = cam.fy * np.stack([y0, y1], axis=1) + cam.cy
        c0 = np.maximum(np.floor(pu.min(axis=1)).astype(int) - 2, 0)
        c1 = np.minimum(np.ceil(pu.max(axis=1)).astype(int) + 3, cam.width)
        r0 = np.maximum(np.floor(pv.min(axis=1)).astype(int) - 2, 0)
        r1 = np.minimum(np.ceil(pv.max(axis=1)).astype(int) + 3, cam.height)
        for i, b in enumerate(np.nonzero(seen)[0]):
            if c0[i] < c1[i] and r0[i] < r1[i]:
                rects[b] = (int(r0[i]), int(r1[i]), int(c0[i]), int(c1[i]))
        return rects

    def cast(self, T_world_cam: npt.ArrayLike) -> tuple[F32, npt.NDArray[np.int16], list[F32]]:
        """Ray parameter t (= optical Z depth, metres), global face id and world ray directions per pixel."""
        T = np.asarray(T_world_cam, dtype=np.float64)
        R, o = T[:3, :3], T[:3, 3]
        R32 = R.astype(np.float32)
        rx, ry = self._rx, self._ry
        d = [R32[i, 0] * rx + R32[i, 1] * ry + R32[i, 2] for i in range(3)]
        for di in d:  # exact zeros would give 0 * inf = nan in the slab test
            di[di == 0] = np.float32(1e-12)
        inv = [np.float32(1.0) / di for di in d]
        pos = [di > 0 for di in d]
        pos8 = [pk.view(np.int8) for pk in pos]
        # face offset 2 * axis + side of the face a ray *enters* through along each axis (side 1 = upper bound)
        enter = [np.int8(2 * k + 1) - pos8[k] for k in range(3)]
        # enclosing box: exit distance, leaving through the upper face when travelling towards +axis
        lo, hi = self._lo[0], self._hi[0]
        t_axis = [np.where(pos[k], np.float32(hi[k] - o[k]), np.float32(lo[k] - o[k])) * inv[k] for k in range(3)]
        t = np.minimum(np.minimum(t_axis[0], t_axis[1]), t_axis[2])
        face = np.where(t == t_axis[0], pos8[0], np.where(t == t_axis[1], pos8[1] + np.int8(2), pos8[2] + np.int8(4)))
        face = face.astype(np.int16)
        rects = self._pixel_rects((self._corners - o) @ R)  # corners R^T (p - o), (B, 8, 3)
        for b in range(1, len(self._lo)):
            rect = rects[b]
            if rect is None:
                continue
            r0, r1, c0, c1 = rect
            sl = (slice(r0, r1), slice(c0, c1))
            tn = tf = f = None
            for k in range(3):
                ik = inv[k][sl]
                a = np.float32(self._lo[b, k] - o[k]) * ik
                c = np.float32(self._hi[b, k] - o[k]) * ik
                t1 = np.minimum(a, c)
                t2 = np.maximum(a, c)
                if tn is None or tf is None or f is None:
                    tn, tf, f = t1, t2, enter[k][sl]
                else:
                    f = np.where(t1 > tn, enter[k][sl], f)
                    tn = np.maximum(tn, t1)
                    tf = np.minimum(tf, t2)
            assert tn is not None and tf is not None and f is not None
            t_sub = t[sl]
            hit = (tn <= tf) & (tn > 0) & (tn < t_sub)
            if not hit.any():
                continue
            np.copyto(t_sub, tn, where=hit)
            np.copyto(face[sl], f + np.int16(6 * b), where=hit)
        return t, face, d

    # ------------------------------------------------------------------ shading
    def render(self, T_world_cam: npt.ArrayLike) -> RenderResult:
        """Noise-free radiance (texture x face brightness), depth and face ids for one pose."""
        T = np.asarray(T_world_cam, dtype=np.float64)
        o = T[:3, 3]
        t, face, d = self.cast(T)
        ft = self.scene.face_table
        axis = np.take(ft["axis"], face)
        is0, is2 = axis == 0, axis == 2
        p = [np.float32(o[k]) + t * d[k] for k in range(3)]
        u = np.where(is0, p[1], p[0])
        v = np.where(is2, p[1], p[2])
        dn = np.where(is0, d[0], np.where(is2, d[2], d[1]))
        inv_texel = np.take(ft["inv_texel"], face)
        tu = u * inv_texel + np.take(ft["off_u"], face)
        tv = v * inv_texel + np.take(ft["off_v"], face)
        # mip level: pixel footprint on the surface in texels = distance / f / cos(incidence) / texel size
        footprint = t * self._footprint_k * inv_texel / np.maximum(np.abs(dn), self._min_cos_norm)
        lod = np.log2(footprint)
        tex = self.scene.atlas.sample(np.take(ft["texture"], face), tu, tv, lod)
        radiance = tex * np.take(ft["brightness"], face)
        return RenderResult(radiance=radiance, depth=t, face=face)

    def render_radiance(self, T_world_cams: list[FloatArray]) -> RenderResult:
        """Average radiance over several poses (motion blur); depth and faces of the middle pose."""
        if not T_world_cams:
            raise ValueError("render_radiance needs at least one pose")
        mid = self.render(T_world_cams[len(T_world_cams) // 2])
        if len(T_world_cams) == 1:
            return mid
        acc = np.zeros_like(mid.radiance)
        for i, T in enumerate(T_world_cams):
            acc += mid.radiance if i == len(T_world_cams) // 2 else self.render(T).radiance
        return RenderResult(radiance=acc / np.float32(len(T_world_cams)), depth=mid.depth, face=mid.face)

    def to_uint8(self, radiance: F32, photometric: Photometric, rng: np.random.Generator | None) -> npt.NDArray[np.uint8]:
        """Apply gain, vignetting, gamma and noise (``rng`` None: no noise); return mono8."""
        img = radiance * np.float32(photometric.gain)
        if photometric.vignetting:
            img = img * (np.float32(1.0) - np.float32(photometric.vignetting) * self._r2)
        if photometric.gamma != 1.0:
            img = np.power(np.clip(img, 0.0, None), np.float32(1.0 / photometric.gamma))
        if rng is not None and (photometric.read_noise or photometric.shot_noise):
            sigma = np.sqrt(np.float32(photometric.read_noise**2) + np.float32(photometric.shot_noise**2) * np.clip(img, 0, 1))
            img = img + sigma * rng.standard_normal(img.shape, dtype=np.float32)
        return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)

    def colorize(self, gray: npt.NDArray[np.uint8], face: npt.NDArray[np.int16]) -> npt.NDArray[np.uint8]:
        """BGR image (H, W, 3) from a mono8 rendering: the grey value times the face's tint."""
        tint = self.scene.face_table["tint"][face]
        return np.clip(gray[..., None].astype(np.float32) * tint, 0, 255).astype(np.uint8)
