"""Geometric estimates of the relative motion from dense flow: robust refinement and a classical baseline.

Both work on the flow the matching stage produced (quarter resolution, pixels of the 640x448 network
image, sampled at cell centres) and the network image's pinhole intrinsics.

- ``refine_motion``: a few iteratively re-weighted Gauss-Newton steps on the Sampson (first-order
  epipolar) distance of the dense correspondences, started from the network's motion. With a flow
  covariance per correspondence (``flow_covariance``: the aperture problem, a flow is known well only
  across image edges) each distance is divided by its expected noise along the epipolar line's normal
  (relative to the median one), so that matches along an edge count little against it. Rotation is
  updated on SO(3), the translation direction on the unit sphere (5 degrees of freedom). Epipolar
  geometry cannot observe the sign of the translation: it is kept from the start value unless the
  reversed direction is clearly better by a cheirality vote of the inliers (points in front of both
  cameras), which repairs pairs where the network's direction is off by more than 90 degrees.
- ``essential_matrix_motion``: the classical baseline, ``cv2.findEssentialMat`` (RANSAC) on the same
  correspondences, then the pose from E chosen by a cheirality vote over the four decompositions.
  (``cv2.recoverPose`` is not used: its default ``distanceThresh`` drops points farther than 50
  baselines, which at 20-30 Hz is nearly all of them, leaving the sign of t arbitrary.)

All motions are ``T_prev_curr`` in the optical frame with a unit-length translation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Optional, Sequence, Tuple

import cv2
import numpy as np
import numpy.typing as npt

from .geometry import hat, make_transform, matrix_from_rotvec, se3_inverse
from .preprocess import Intrinsics

FloatArray = npt.NDArray[np.float64]

CAUCHY_SCALE_PX = 0.5
"""Scale of the Cauchy robust weight on the (noise-weighted) Sampson distance, in pixels at the median flow noise."""
CHEIRALITY_INLIER_PX = 2.0
"""Correspondences within this (noise-weighted) Sampson distance vote on the sign of the translation."""
CONVERGED_COST_FRACTION = 1e-4
"""Gauss-Newton stops when an iteration lowers the robust cost by less than this fraction."""
SIGN_FLIP_MARGIN = 1.5
"""The translation is reversed only if the reversed one puts this many times more inliers in front of both cameras."""
IMAGE_NOISE_GRAY = 2.0
"""Image noise (grey levels, std) in the flow's noise model (``flow_covariance``)."""
MATCH_WINDOW_PX2 = 64.0
"""Pixels whose gradients determine one flow vector in the noise model (DIS's 8x8 patches)."""
TENSOR_REGULARISER = 0.1
"""Added to the structure tensor's diagonal (grey^2/px^2): textureless cells get a large but finite variance."""
FLOW_NOISE_FLOOR_PX = 0.1
"""Flow noise (px, std) that no texture removes (interpolation, model error), added in quadrature along the normal."""


@dataclass(frozen=True)
class Correspondences:
    """Normalised image coordinates (N, 3) of matched points in the previous (x1) and current (x2) frame, and
    optionally the covariance (3, N) = (xx, xy, yy) of each x2 in pixels^2 (``flow_covariance``). ``focal_px`` is
    the mean focal length (it turns normalised distances into pixels), ``fx_over_fy`` the pixel aspect ratio."""

    x1: FloatArray
    x2: FloatArray
    focal_px: float
    flow_cov: Optional[FloatArray] = None
    fx_over_fy: float = 1.0

    def every(self, n: int) -> "Correspondences":
        """Every ``n``-th correspondence (a cheaper sample, e.g. for RANSAC)."""
        cov = None if self.flow_cov is None else self.flow_cov[:, ::n]
        return Correspondences(self.x1[::n], self.x2[::n], self.focal_px, cov, self.fx_over_fy)

    # Transposed copies (3, N): numpy's elementwise loops are fast along the long axis.
    @cached_property
    def x1_t(self) -> FloatArray:
        return np.ascontiguousarray(self.x1.T)

    @cached_property
    def x2_t(self) -> FloatArray:
        return np.ascontiguousarray(self.x2.T)

    @cached_property
    def outer_t(self) -> FloatArray:
        """(9, N) columns ``vec(x2 x1^T)`` (row-major), so that ``x2^T M x1 = vec(M) @ outer_t`` for any 3x3 ``M``."""
        return (self.x2_t[:, None, :] * self.x1_t[None, :, :]).reshape(9, -1)

    @cached_property
    def stacked_t(self) -> FloatArray:
        """(6, N) ``x1_t`` over ``x2_t``: one matrix product (with ``_line_rows``) gives rows of ``M x1`` and of
        ``M^T x2`` at once."""
        return np.vstack((self.x1_t, self.x2_t))


def camera_matrix(k: Intrinsics) -> FloatArray:
    """3x3 camera matrix ``K`` (OpenCV/ROS convention, as ``Intrinsics``)."""
    return np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])


def flow_covariance(gray: npt.NDArray[np.uint8], grid_hw: Tuple[int, int]) -> FloatArray:
    """Covariance (3, h, w) = (xx, xy, yy), px^2, of flow measured from ``gray`` (the previous frame's network image)
    on the (h, w) cell grid: ``IMAGE_NOISE_GRAY^2 / MATCH_WINDOW_PX2 * (S + TENSOR_REGULARISER I)^-1``, ``S`` the
    structure tensor (grey^2/px^2, Sobel gradients) averaged over the cell and its 8 neighbours (the aperture
    problem: along an edge the flow is unknown, across it well measured)."""
    if gray.dtype != np.uint8 or gray.ndim != 2:
        raise ValueError(f"flow_covariance needs an (H, W) uint8 image, got {gray.dtype} {gray.shape}")
    h, w = grid_hw
    gx = cv2.Sobel(gray, cv2.CV_16S, 1, 0, ksize=3)  # 8 x the gradient in grey levels per pixel (exact integers)
    gy = cv2.Sobel(gray, cv2.CV_16S, 0, 1, ksize=3)
    # Each product in float32 is exact (3x3 Sobel: |gx gy| <= 1020^2 < 2^24; not so with ksize 5), and so is dividing
    # by Sobel's gain squared (64): the same values as float gradients in grey levels per pixel.
    sxx, sxy, syy = (np.asarray(cv2.blur(cv2.resize(cv2.multiply(a, b, scale=1.0 / 64.0, dtype=cv2.CV_32F), (w, h),
                                                    interpolation=cv2.INTER_AREA), (3, 3)), dtype=np.float64)
                     for a, b in ((gx, gx), (gx, gy), (gy, gy)))
    sxx += TENSOR_REGULARISER
    syy += TENSOR_REGULARISER
    gain = IMAGE_NOISE_GRAY**2 / MATCH_WINDOW_PX2 / (sxx * syy - sxy * sxy)
    return np.stack((syy * gain, -sxy * gain, sxx * gain))


def correspondences_from_flow(
    flow_quarter_px: FloatArray, k: Intrinsics, stride: int = 1, flow_cov: Optional[FloatArray] = None
) -> Correspondences:
    """Dense matches from (2, h, w) quarter-resolution flow; every ``stride``-th cell in each direction, with the
    cells' flow covariance when ``flow_cov`` (3, h, w) is given."""
    _, hq, wq = flow_quarter_px.shape
    if flow_cov is not None and flow_cov.shape != (3, hq, wq):
        raise ValueError(f"flow_cov must have shape (3, {hq}, {wq}) like the flow, got {flow_cov.shape}")
    scale = k.width / wq
    ys, xs = np.mgrid[0:hq:stride, 0:wq:stride]
    u1 = np.stack(((xs + 0.5) * scale - 0.5, (ys + 0.5) * scale - 0.5), -1).reshape(-1, 2)
    u2 = u1 + flow_quarter_px[:, ::stride, ::stride].reshape(2, -1).T  # the cells of ys, xs (slicing: no gather)
    kinv = np.linalg.inv(camera_matrix(k))
    ones = np.ones((len(u1), 1))
    x1 = np.hstack((u1, ones)) @ kinv.T
    x2 = np.hstack((u2, ones)) @ kinv.T
    keep = np.all(np.isfinite(x2), axis=1)
    cov = None if flow_cov is None else flow_cov[:, ::stride, ::stride].reshape(3, -1)[:, keep]
    return Correspondences(x1[keep], x2[keep], 0.5 * (k.fx + k.fy), cov, k.fx / k.fy)


SampsonTerms = Tuple[FloatArray, FloatArray, FloatArray, FloatArray]
"""``_epipolar_terms`` (the (4, N) rows ``(E x1)_0, (E x1)_1, (E^T x2)_0, (E^T x2)_1``, the epipolar numerator
``x2^T E x1``, the Sampson denominator (squared)) and each distance's factor ``focal_px * weight / sqrt(s)``
(``weight``: ``_noise_weights``, ones without a flow covariance), so that the minimised distance is ``num * factor``."""


def sampson_distances(c: Correspondences, T_prev_curr: FloatArray) -> FloatArray:
    """Signed Sampson distance (pixels, unweighted) of every correspondence under the motion ``T_prev_curr``."""
    _, num, s = _epipolar_terms(c, _essential(T_prev_curr))
    return np.asarray(num / np.sqrt(s) * c.focal_px, dtype=np.float64)


def _distances(terms: SampsonTerms) -> FloatArray:
    """The Sampson distances (px) times their noise weights: what the refinement minimises."""
    _, num, _, factor = terms
    return np.asarray(num * factor, dtype=np.float64)


def _noise_weights(c: Correspondences, ex1: FloatArray) -> FloatArray:
    """``sqrt(median(var) / var)`` of each correspondence, ``var`` the flow's variance (px^2) along the normal of its
    epipolar line in the image (``(l_0 / fx, l_1 / fy)`` for the normalised line ``l = E x1``, of which ``ex1``
    holds at least the first two rows) plus ``FLOW_NOISE_FLOOR_PX^2``."""
    if c.flow_cov is None or ex1.shape[1] == 0:
        return np.ones(ex1.shape[1])
    cxx, cxy, cyy = c.flow_cov
    nx, ny = ex1[0], ex1[1] * c.fx_over_fy  # the normal in pixels, up to the common factor 1 / fx
    nx2, ny2 = nx * nx, ny * ny
    var = nx2 * cxx
    var += (2.0 * nx * ny) * cxy
    var += ny2 * cyy
    var /= np.maximum(nx2 + ny2, 1e-36)
    np.maximum(var, 0.0, out=var)  # a covariance that is not positive semi-definite gives no negative variance
    var += FLOW_NOISE_FLOOR_PX**2
    return np.asarray(np.sqrt(_median(var) / var), dtype=np.float64)


def _median(values: FloatArray) -> float:
    """``np.median`` of a 1-D array (the same value) at a third of its overhead on ~1000 values."""
    n = values.shape[0]
    k = n // 2
    if n % 2:
        return float(np.partition(values, k)[k])
    low, high = np.partition(values, (k - 1, k))[k - 1:k + 1]
    return float(0.5 * (low + high))


def _line_rows(m: FloatArray) -> FloatArray:
    """(..., 4, 6) of (..., 3, 3) matrices ``M``; times ``stacked_t`` they give the rows ``(M x1)_0, (M x1)_1,
    (M^T x2)_0, (M^T x2)_1``."""
    rows = np.zeros(m.shape[:-2] + (4, 6))
    rows[..., :2, :3] = m[..., :2, :]
    rows[..., 2:, 3:] = np.swapaxes(m[..., :, :2], -1, -2)
    return rows


def _epipolar_terms(c: Correspondences, e: FloatArray) -> "tuple[FloatArray, FloatArray, FloatArray]":
    """The (4, N) rows ``(E x1)_0, (E x1)_1, (E^T x2)_0, (E^T x2)_1``, ``x2^T E x1`` and the Sampson denominator
    (their sum of squares, clamped to >= 1e-18) of the essential matrix ``e``."""
    rows = _line_rows(e) @ c.stacked_t
    num = e.reshape(9) @ c.outer_t
    s = np.maximum(np.einsum("ij,ij->j", rows, rows), 1e-18)
    return rows, num, s


def _sampson_terms(c: Correspondences, e: FloatArray) -> SampsonTerms:
    """The ``SampsonTerms`` of the essential matrix ``e``."""
    rows, num, s = _epipolar_terms(c, e)
    factor = _noise_weights(c, rows)
    factor *= c.focal_px
    factor /= np.sqrt(s)
    return rows, num, s, factor


def _tangent_basis(t: FloatArray) -> FloatArray:
    """Two unit vectors orthogonal to unit ``t`` (3, 2). Scalar arithmetic: called every iteration on 3 numbers."""
    x, y, z = t.tolist()
    # b1 = t x helper with helper = e_x (or e_y when t is close to e_x); b2 = t x b1.
    b1x, b1y, b1z = (0.0, z, -y) if abs(x) < 0.9 else (-z, 0.0, x)
    norm = math.sqrt(b1x * b1x + b1y * b1y + b1z * b1z)
    b1x, b1y, b1z = b1x / norm, b1y / norm, b1z / norm
    return np.array([[b1x, y * b1z - z * b1y], [b1y, z * b1x - x * b1z], [b1z, x * b1y - y * b1x]])


def _compose(rotation: FloatArray, t: FloatArray, delta: FloatArray, basis: FloatArray) -> FloatArray:
    r_new = matrix_from_rotvec(delta[:3]) @ rotation
    t_new = t + basis @ delta[3:]
    return make_transform(r_new, t_new / math.sqrt(float(t_new @ t_new)))


def _cauchy_u(residual: FloatArray) -> FloatArray:
    """``(residual / CAUCHY_SCALE_PX)^2``: the robust cost is ``sum(log1p(u))``, the IRLS weights ``1 / (1 + u)``."""
    u = residual / CAUCHY_SCALE_PX
    u *= u
    return u


def _robust_cost(u: FloatArray) -> float:
    return float(np.sum(np.log1p(u)))


def _essential(T_prev_curr: FloatArray) -> FloatArray:
    """``E = [t]x R`` of ``T_curr_prev`` (so that ``x2^T E x1 = 0``), i.e. ``-R^T [t]x`` of ``T_prev_curr = (R, t)``."""
    return -T_prev_curr[:3, :3].T @ hat(T_prev_curr[:3, 3])


_AXES = np.arange(3)
_HESSIAN_DAMPING = 1e-9 * np.eye(5)
"""Added to the Gauss-Newton matrix so that a degenerate set of correspondences still gives a finite step."""


def _essential_jacobian(rotation: FloatArray, t: FloatArray, basis: FloatArray) -> FloatArray:
    """d E / d (rotation increment, translation tangent increment) at ``T_prev_curr = (R, t)``, (5, 3, 3).

    ``E = -R^T [t]x``; ``_compose`` perturbs ``R <- exp([dr]x) R`` and ``t <- normalise(t + B dt)``, so to first
    order ``dE/dr_j = R^T [e_j]x [t]x = (R^T t) e_j^T - t_j R^T`` and ``dE/dt_j = -R^T [b_j]x`` (``b_j``
    orthogonal to the unit ``t``).
    """
    rt = rotation.T
    d_e = np.empty((5, 3, 3))
    np.multiply.outer(-t, rt, out=d_e[:3])
    d_e[_AXES, :, _AXES] += rt @ t  # d_e[j, i, j] += (R^T t)_i
    np.matmul(-rt, np.stack((hat(basis[:, 0]), hat(basis[:, 1]))), out=d_e[3:])
    return d_e


def _jacobian(c: Correspondences, T: FloatArray, basis: FloatArray, terms: SampsonTerms) -> FloatArray:
    """Analytic derivative (5, N) of the Sampson distances (px) at ``T`` in ``_compose``'s parameters, from the
    ``SampsonTerms`` at ``T`` (computed once per candidate, for its cost), times the noise weights (held fixed, as
    iteratively re-weighted least squares does).

    With ``D = dE/dp`` and ``g`` the four line rows of ``E`` (``_line_rows``): ``d num = x2^T D x1`` and
    ``d s = 2 g . dg``, ``dg`` the same rows of ``D``; so
    ``d (num * f w / sqrt(s)) = (d num - num / s * g . dg) * factor``.
    """
    rows, num, s, factor = terms
    d_e = _essential_jacobian(T[:3, :3], T[:3, 3], basis)  # (p, j, k)
    dnum = d_e.reshape(5, 9) @ c.outer_t  # (5, N)
    d_rows = (_line_rows(d_e).transpose(1, 0, 2).reshape(20, 6) @ c.stacked_t).reshape(4, 5, -1)  # (row, p, N)
    half_ds = rows[0] * d_rows[0]
    for i in range(1, 4):
        half_ds += rows[i] * d_rows[i]
    half_ds *= num / s
    dnum -= half_ds
    dnum *= factor
    return dnum


def _gauss_newton(c: Correspondences, T_start: FloatArray, iterations: int) -> "tuple[FloatArray, FloatArray, float]":
    """IRLS Gauss-Newton from ``T_start`` (unit translation) with the analytic Jacobian; returns (T, residuals px,
    their robust cost)."""
    current = T_start
    terms = _sampson_terms(c, _essential(current))
    residual = _distances(terms)
    u = _cauchy_u(residual)
    cost = _robust_cost(u)
    for _ in range(iterations):
        rotation, t = current[:3, :3], current[:3, 3]
        basis = _tangent_basis(t)
        jac = _jacobian(c, current, basis, terms)
        u += 1.0
        jw = jac / u  # the IRLS weights 1 / (1 + u)
        delta = -np.linalg.solve(jw @ jac.T + _HESSIAN_DAMPING, jw @ residual)
        candidate = _compose(rotation, t, delta, basis)
        cand_terms = _sampson_terms(c, _essential(candidate))
        cand_res = _distances(cand_terms)
        u = _cauchy_u(cand_res)
        cand_cost = _robust_cost(u)
        if not np.all(np.isfinite(cand_res)) or cand_cost >= cost:
            break
        converged = cost - cand_cost < CONVERGED_COST_FRACTION * cost
        current, terms, residual, cost = candidate, cand_terms, cand_res, cand_cost
        if converged:
            break
    return current, residual, cost


def refine_motion(
    c: Correspondences, T_init: FloatArray, iterations: int = 8, extra_starts: Sequence[FloatArray] = ()
) -> Tuple[FloatArray, float]:
    """Robust Gauss-Newton refinement on the (noise-weighted) Sampson distance; returns (T, median unweighted
    distance px).

    Starts from ``T_init`` (the network's motion) and from each of ``extra_starts`` (e.g. the
    essential-matrix solution, which escapes the rotation/translation ambiguity the network can fall
    into) and keeps the result with the lowest robust cost; a start with a zero translation is skipped. Returns
    ``T_init`` unchanged when no start has a translation or there are fewer than 8 correspondences.
    """
    moving = [start for start in (T_init, *extra_starts) if np.linalg.norm(start[:3, 3]) >= 1e-9]
    if not moving or len(c.x1) < 8:
        return T_init.copy(), float(np.median(np.abs(sampson_distances(c, T_init)))) if len(c.x1) else float("nan")
    best: Optional[Tuple[FloatArray, FloatArray, float]] = None
    for start in moving:
        t = start[:3, 3]
        T, residual, cost = _gauss_newton(c, make_transform(start[:3, :3], t / np.linalg.norm(t)), iterations)
        if best is None or cost < best[2]:
            best = (T, residual, cost)
    assert best is not None
    return _vote_sign(c, best[0], best[1]), float(np.median(np.abs(sampson_distances(c, best[0]))))


def _vote_sign(c: Correspondences, T: FloatArray, residual: FloatArray) -> FloatArray:
    """``T`` or ``T`` with its translation reversed, whichever clearly wins the cheirality vote of the inliers."""
    inliers = np.abs(residual) < CHEIRALITY_INLIER_PX
    if np.count_nonzero(inliers) < 8:
        return T
    x1, x2 = c.x1[inliers], c.x2[inliers]
    flipped = T.copy()
    flipped[:3, 3] *= -1.0
    keep = _cheirality_votes(x1, x2, se3_inverse(T))
    other = _cheirality_votes(x1, x2, se3_inverse(flipped))
    return flipped if other > SIGN_FLIP_MARGIN * keep else T


def essential_matrix_motion(
    c: Correspondences, k: Intrinsics, threshold_px: float = 1.0, seed: int = 0, max_iterations: int = 1000
) -> Optional[FloatArray]:
    """Classical baseline: RANSAC essential matrix + cheirality vote; ``None`` when no E is found.

    RANSAC stops early once 99.9 % confidence is reached (a few ms on a good pair); ``max_iterations`` bounds
    the time on hopeless pairs (1000 iterations of the 5-point solver take ~0.45 s on the 2-core machine).
    """
    if len(c.x1) < 8:
        return None
    cv2.setRNGSeed(seed)
    kmat = camera_matrix(k)
    p1 = (c.x1 @ kmat.T)[:, :2]
    p2 = (c.x2 @ kmat.T)[:, :2]
    try:
        e, inliers = cv2.findEssentialMat(p1, p2, kmat, method=cv2.RANSAC, prob=0.999, threshold=threshold_px,
                                          maxIters=max_iterations)
    except cv2.error:  # degenerate input, e.g. no motion at all: OpenCV's polynomial solver asserts
        return None
    if e is None or e.shape != (3, 3):
        return None
    mask = inliers.ravel().astype(bool) if inliers is not None else np.ones(len(p1), bool)
    r1, r2, t = cv2.decomposeEssentialMat(e)
    best: Optional[FloatArray] = None
    best_votes = -1
    x1, x2 = c.x1[mask], c.x2[mask]
    for rotation in (r1, r2):
        for sign in (1.0, -1.0):
            T_curr_prev = make_transform(rotation, sign * t.ravel())
            votes = _cheirality_votes(x1, x2, T_curr_prev)
            if votes > best_votes:
                best, best_votes = T_curr_prev, votes
    assert best is not None
    return se3_inverse(best)


def _cheirality_votes(x1: FloatArray, x2: FloatArray, T_curr_prev: FloatArray) -> int:
    """Number of correspondences triangulated in front of both cameras (midpoint method)."""
    r, t = T_curr_prev[:3, :3], T_curr_prev[:3, 3]
    # Solve d1 * R x1 + t = d2 * x2 for depths (d1, d2) in least squares.
    a = r @ x1.T  # (3, N)
    b = x2.T
    aa = np.einsum("ij,ij->j", a, a)
    bb = np.einsum("ij,ij->j", b, b)
    ab = np.einsum("ij,ij->j", a, b)
    at = a.T @ t
    bt = b.T @ t
    det = aa * bb - ab**2
    ok = np.abs(det) > 1e-12
    d1 = np.where(ok, (ab * bt - bb * at) / np.where(ok, det, 1.0), 0.0)
    d2 = np.where(ok, (aa * bt - ab * at) / np.where(ok, det, 1.0), 0.0)
    return int(np.sum((d1 > 0) & (d2 > 0)))
