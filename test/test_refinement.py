"""Geometric refinement and the essential-matrix baseline on exact flow of a known motion."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from tartanvo_ros.geometry import make_transform, matrix_from_rotvec, rotation_angle, se3_inverse
from tartanvo_ros.preprocess import Intrinsics
from tartanvo_ros.refinement import (
    correspondences_from_flow,
    essential_matrix_motion,
    refine_motion,
    sampson_distances,
)

K = Intrinsics(fx=320.0, fy=320.0, cx=319.5, cy=223.5, width=640, height=448)


def exact_quarter_flow(T_prev_curr: np.ndarray, seed: int = 0) -> np.ndarray:
    """(2, 112, 160) flow in pixels of the 640x448 image for a random-depth scene seen from two poses."""
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:112, 0:160]
    u = (xs + 0.5) * 4 - 0.5
    v = (ys + 0.5) * 4 - 0.5
    depth = rng.uniform(2.0, 10.0, size=u.shape)
    X1 = np.stack(((u - K.cx) / K.fx * depth, (v - K.cy) / K.fy * depth, depth), -1).reshape(-1, 3)
    T_curr_prev = se3_inverse(T_prev_curr)
    X2 = X1 @ T_curr_prev[:3, :3].T + T_curr_prev[:3, 3]
    u2 = K.fx * X2[:, 0] / X2[:, 2] + K.cx
    v2 = K.fy * X2[:, 1] / X2[:, 2] + K.cy
    return np.stack((u2.reshape(u.shape) - u, v2.reshape(v.shape) - v))


def motion(rotvec_deg, direction) -> np.ndarray:
    t = np.asarray(direction, float)
    return make_transform(matrix_from_rotvec(np.radians(rotvec_deg)), t / np.linalg.norm(t))


def direction_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


TRUTH = motion([1.0, -2.0, 0.5], [0.3, -0.1, 1.0])


def test_sampson_distance_is_zero_for_the_true_motion_and_not_for_another():
    c = correspondences_from_flow(exact_quarter_flow(TRUTH), K)
    assert np.max(np.abs(sampson_distances(c, TRUTH))) < 1e-6
    assert np.median(np.abs(sampson_distances(c, motion([1.0, -1.0, 0.5], [0.3, -0.1, 1.0])))) > 0.5


def test_essential_matrix_baseline_recovers_known_motion_with_sign():
    c = correspondences_from_flow(exact_quarter_flow(TRUTH), K, stride=2)
    T = essential_matrix_motion(c, K)
    assert T is not None
    assert rotation_angle(T[:3, :3].T @ TRUTH[:3, :3]) < np.radians(0.05)
    assert direction_error_deg(T[:3, 3], TRUTH[:3, 3]) < 1.0  # sign included: the vote picks the right one


def test_essential_matrix_baseline_backward_motion_sign():
    truth = motion([0.0, 1.0, 0.0], [0.0, 0.0, -1.0])
    T = essential_matrix_motion(correspondences_from_flow(exact_quarter_flow(truth), K, stride=2), K)
    assert T is not None and direction_error_deg(T[:3, 3], truth[:3, 3]) < 1.0


def test_refinement_converges_from_a_perturbed_start():
    c = correspondences_from_flow(exact_quarter_flow(TRUTH), K, stride=2)
    start = make_transform(matrix_from_rotvec(np.radians([0.8, 0.6, -0.5])) @ TRUTH[:3, :3], TRUTH[:3, 3] + [0.25, 0.1, 0])
    start[:3, 3] /= np.linalg.norm(start[:3, 3])
    assert direction_error_deg(start[:3, 3], TRUTH[:3, 3]) > 10
    T, median_px = refine_motion(c, start, iterations=10)
    assert rotation_angle(T[:3, :3].T @ TRUTH[:3, :3]) < np.radians(0.02)
    assert direction_error_deg(T[:3, 3], TRUTH[:3, 3]) < 0.5
    assert median_px < 0.01


def test_refinement_is_robust_to_outliers_and_noise():
    flow = exact_quarter_flow(TRUTH, seed=1)
    rng = np.random.default_rng(2)
    flow = flow + rng.normal(0, 0.3, flow.shape)
    outliers = rng.random(flow.shape[1:]) < 0.2
    flow[:, outliers] += rng.uniform(-30, 30, (2, int(outliers.sum())))
    c = correspondences_from_flow(flow, K, stride=2)
    start = make_transform(matrix_from_rotvec(np.radians([0.5, 0.3, 0.0])) @ TRUTH[:3, :3], TRUTH[:3, 3] + [0.1, 0, 0])
    start[:3, 3] /= np.linalg.norm(start[:3, 3])
    T, _ = refine_motion(c, start, iterations=10)
    assert rotation_angle(T[:3, :3].T @ TRUTH[:3, :3]) < np.radians(0.1)
    assert direction_error_deg(T[:3, 3], TRUTH[:3, 3]) < 3.0


def test_refinement_keeps_a_zero_translation_start():
    c = correspondences_from_flow(exact_quarter_flow(TRUTH), K, stride=4)
    start = make_transform(np.eye(3), np.zeros(3))
    T, _ = refine_motion(c, start)
    np.testing.assert_array_equal(T, start)


def test_a_zero_translation_start_leaves_the_other_starts():
    """A network motion without translation is skipped, not returned, when another start (E's) has one."""
    c = correspondences_from_flow(exact_quarter_flow(TRUTH), K, stride=4)
    rough = motion([1.2, -1.8, 0.4], [0.35, -0.05, 1.0])
    T, residual = refine_motion(c, make_transform(np.eye(3), np.zeros(3)), iterations=10, extra_starts=[rough])
    assert np.linalg.norm(T[:3, 3]) == pytest.approx(1.0)
    assert direction_error_deg(T[:3, 3], TRUTH[:3, 3]) < 0.5 and residual < 1e-3


@pytest.mark.parametrize("stride", [1, 3])
def test_correspondences_cell_centres(stride):
    c = correspondences_from_flow(np.zeros((2, 112, 160)), K, stride=stride)
    # Quarter cell (0, 0) is centred on full-resolution pixel 1.5, (159, 111) on 637.5, 445.5.
    np.testing.assert_allclose(c.x1[0], [(1.5 - K.cx) / K.fx, (1.5 - K.cy) / K.fy, 1.0])
    assert len(c.x1) == len(range(0, 112, stride)) * len(range(0, 160, stride))


def test_refinement_repairs_a_reversed_translation_by_cheirality():
    c = correspondences_from_flow(exact_quarter_flow(TRUTH), K, stride=2)
    start = make_transform(TRUTH[:3, :3], -TRUTH[:3, 3] + [0.05, 0.0, 0.0])
    start[:3, 3] /= np.linalg.norm(start[:3, 3])
    T, _ = refine_motion(c, start, iterations=10)
    assert direction_error_deg(T[:3, 3], TRUTH[:3, 3]) < 0.5


def test_refinement_keeps_the_better_of_several_starts():
    c = correspondences_from_flow(exact_quarter_flow(TRUTH), K, stride=2)
    far = motion([3.0, 4.0, -2.0], [1.0, 0.5, 0.2])  # a start the local search cannot repair in 1 step
    T_single, cost_single = refine_motion(c, far, iterations=1)
    T_multi, cost_multi = refine_motion(c, far, iterations=1, extra_starts=[TRUTH])
    assert cost_multi < 1e-3 < cost_single
    assert direction_error_deg(T_multi[:3, 3], TRUTH[:3, 3]) < 0.1


def test_sampson_jacobian_matches_finite_differences_of_the_motion_update():
    from tartanvo_ros.refinement import _compose, _essential, _jacobian, _sampson_terms, _tangent_basis

    rng = np.random.default_rng(5)
    c = correspondences_from_flow(exact_quarter_flow(TRUTH) + rng.normal(0, 1.0, (2, 112, 160)), K, stride=8)
    T = motion([0.5, 1.0, -0.3], [0.2, 0.1, 1.0])
    basis = _tangent_basis(T[:3, 3])
    residual = sampson_distances(c, T)
    jac = _jacobian(c, T, basis, _sampson_terms(c, _essential(T)))
    assert jac.shape == (5, len(residual))
    h = 1e-7
    for j in range(5):
        plus = sampson_distances(c, _compose(T[:3, :3], T[:3, 3], h * np.eye(5)[j], basis))
        np.testing.assert_allclose(jac[j], (plus - residual) / h, rtol=1e-3, atol=1e-3)


def test_noise_weighted_jacobian_matches_finite_differences_with_the_weights_held_fixed():
    """With a flow covariance the minimised distances are the Sampson distances times noise weights fixed at T (IRLS)."""
    from tartanvo_ros.refinement import (_compose, _distances, _essential, _jacobian, _noise_weights, _sampson_terms,
                                         _tangent_basis, flow_covariance)

    rng = np.random.default_rng(6)
    gray = cv2.GaussianBlur(rng.integers(0, 256, (448, 640)).astype(np.uint8), (0, 0), 3.0)
    cov = flow_covariance(gray, (112, 160))
    c = correspondences_from_flow(exact_quarter_flow(TRUTH) + rng.normal(0, 1.0, (2, 112, 160)), K, stride=8, flow_cov=cov)
    T = motion([0.5, 1.0, -0.3], [0.2, 0.1, 1.0])
    basis = _tangent_basis(T[:3, 3])
    terms = _sampson_terms(c, _essential(T))
    weight = _noise_weights(c, terms[0])
    assert np.ptp(weight) > 0.5  # the weights matter here
    residual = sampson_distances(c, T)
    np.testing.assert_allclose(_distances(terms), residual * weight, rtol=1e-12, atol=1e-12)
    jac = _jacobian(c, T, basis, terms)
    h = 1e-7
    for j in range(5):
        plus = sampson_distances(c, _compose(T[:3, :3], T[:3, 3], h * np.eye(5)[j], basis))
        np.testing.assert_allclose(jac[j], (plus - residual) * weight / h, rtol=1e-3, atol=1e-3)


def test_degenerate_flow_gives_no_essential_matrix_and_refinement_the_rotation_it_implies():
    """Zero flow: no essential matrix; the refinement, started from a turning motion, ends at no rotation (what zero
    flow says) with a finite unit translation (its direction is not observable)."""
    c = correspondences_from_flow(np.zeros((2, 112, 160)), K, stride=2)
    assert essential_matrix_motion(c, K) is None
    assert rotation_angle(TRUTH[:3, :3]) > 1e-2  # the start does turn
    T, _ = refine_motion(c, TRUTH)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), rtol=0, atol=1e-9)
    assert np.all(np.isfinite(T)) and np.linalg.norm(T[:3, 3]) == pytest.approx(1.0)


# --- the flow's noise model (aperture problem) -------------------------------------------------------------


def test_flow_covariance_of_a_flat_image_is_the_regularised_isotropic_bound():
    from tartanvo_ros.refinement import IMAGE_NOISE_GRAY, MATCH_WINDOW_PX2, TENSOR_REGULARISER, flow_covariance

    cov = flow_covariance(np.full((448, 640), 90, np.uint8), (112, 160))
    assert cov.shape == (3, 112, 160)
    bound = IMAGE_NOISE_GRAY**2 / MATCH_WINDOW_PX2 / TENSOR_REGULARISER
    np.testing.assert_allclose(cov[0], bound, rtol=1e-6)
    np.testing.assert_allclose(cov[2], bound, rtol=1e-6)
    np.testing.assert_allclose(cov[1], 0.0, atol=1e-12)


def test_flow_covariance_equals_the_float_gradient_formulation_bit_for_bit():
    """The integer Sobel path is exact: the same values as float32 gradients (grey levels per pixel) and products."""
    from tartanvo_ros.refinement import IMAGE_NOISE_GRAY, MATCH_WINDOW_PX2, TENSOR_REGULARISER, flow_covariance

    rng = np.random.default_rng(3)
    gray = rng.integers(0, 256, (448, 640)).astype(np.uint8)
    gray[100:200, 300:] = 255  # saturated steps: the largest gradients (1020 / 8 grey levels per pixel)
    gray[100:200, :300] = 0
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    sxx, sxy, syy = (cv2.blur(cv2.resize(p, (160, 112), interpolation=cv2.INTER_AREA), (3, 3)).astype(np.float64)
                     for p in (gx * gx, gx * gy, gy * gy))
    sxx += TENSOR_REGULARISER
    syy += TENSOR_REGULARISER
    gain = IMAGE_NOISE_GRAY**2 / MATCH_WINDOW_PX2 / (sxx * syy - sxy * sxy)
    np.testing.assert_array_equal(flow_covariance(gray, (112, 160)), np.stack((syy * gain, -sxy * gain, sxx * gain)))


def test_flow_covariance_is_small_across_an_edge_and_large_along_it():
    from tartanvo_ros.refinement import flow_covariance

    xs = np.arange(640)
    stripes = np.tile(128 + 60 * np.sin(2 * np.pi * xs / 16.0), (448, 1)).astype(np.uint8)  # vertical stripes
    cov = flow_covariance(stripes, (112, 160))
    inner = cov[:, 2:-2, 2:-2]
    assert np.all(inner[0] < 0.01)  # horizontal flow (across the stripes): well measured
    assert np.all(inner[2] > 0.5)  # vertical flow (along them): only the regulariser bounds it
    assert np.max(np.abs(inner[1])) < 1e-3
    np.testing.assert_allclose(flow_covariance(np.ascontiguousarray(stripes.T[:448, :640]), (112, 160))[0, 2:-2, 2:-2] > 0.5,
                               True)  # the same stripes turned horizontal: now x is the unknown direction


def test_flow_covariance_rejects_non_gray_images():
    from tartanvo_ros.refinement import flow_covariance

    with pytest.raises(ValueError, match="uint8"):
        flow_covariance(np.zeros((448, 640), np.float32), (112, 160))


def test_correspondences_carry_the_covariance_of_their_cells():
    rng = np.random.default_rng(2)
    cov = rng.uniform(0.01, 1.0, (3, 112, 160))
    flow = exact_quarter_flow(TRUTH)
    flow[0, 0, 4] = np.nan  # cell (row 0, column 4): dropped together with its covariance
    c = correspondences_from_flow(flow, K, stride=4, flow_cov=cov)
    expected = cov[:, ::4, ::4].reshape(3, -1)
    np.testing.assert_array_equal(c.flow_cov, np.delete(expected, 1, axis=1))
    np.testing.assert_array_equal(c.every(3).flow_cov, c.flow_cov[:, ::3])
    with pytest.raises(ValueError, match="shape"):
        correspondences_from_flow(flow, K, flow_cov=cov[:, :-1])


def test_uniform_covariance_changes_nothing_and_distances_stay_unweighted():
    rng = np.random.default_rng(3)
    flow = exact_quarter_flow(TRUTH) + rng.normal(0, 0.5, (2, 112, 160))
    plain = correspondences_from_flow(flow, K, stride=4)
    uniform = correspondences_from_flow(flow, K, stride=4, flow_cov=np.stack([np.full((112, 160), v) for v in (0.2, 0.0, 0.2)]))
    start = motion([0.8, -1.5, 0.4], [0.35, -0.2, 1.0])
    T_plain, med_plain = refine_motion(plain, start)
    T_uniform, med_uniform = refine_motion(uniform, start)
    np.testing.assert_allclose(T_uniform, T_plain, atol=1e-12)
    assert med_uniform == pytest.approx(med_plain)
    skewed = correspondences_from_flow(flow, K, stride=4, flow_cov=rng.uniform(0.01, 1.0, (3, 112, 160)) * [[[1]], [[0]], [[1]]])
    np.testing.assert_array_equal(sampson_distances(skewed, start), sampson_distances(plain, start))  # pixels, unweighted


def test_weighting_by_the_flow_covariance_discounts_matches_along_edges():
    """Half the cells have flow noise of 2 px along one axis (an edge's direction) and say so in their covariance:
    the weighted refinement is more accurate than the unweighted one."""
    errors = {"weighted": [], "unweighted": []}
    for seed in range(6):
        rng = np.random.default_rng(100 + seed)
        flow = exact_quarter_flow(TRUTH, seed=seed)
        cov = np.zeros((3, 112, 160))
        cov[0] = cov[2] = 0.05**2
        along_x = rng.random((112, 160)) < 0.5
        flow[0][along_x] += rng.normal(0, 2.0, np.count_nonzero(along_x))
        cov[0][along_x] = 2.0**2
        flow += rng.normal(0, 0.05, flow.shape)
        for name, c in (("weighted", correspondences_from_flow(flow, K, stride=2, flow_cov=cov)),
                        ("unweighted", correspondences_from_flow(flow, K, stride=2))):
            T, _ = refine_motion(c, motion([0.8, -1.8, 0.6], [0.25, -0.05, 1.0]))
            errors[name].append(direction_error_deg(T[:3, 3], TRUTH[:3, 3]) + np.degrees(rotation_angle(T[:3, :3].T @ TRUTH[:3, :3])))
    assert np.mean(errors["weighted"]) < 0.5 * np.mean(errors["unweighted"])


def test_a_covariance_that_is_not_positive_semi_definite_gives_finite_weights():
    bad = np.stack([np.full((112, 160), 0.01), np.full((112, 160), 1.0), np.full((112, 160), 0.01)])  # |cxy| > cxx, cyy
    c = correspondences_from_flow(exact_quarter_flow(TRUTH), K, stride=4, flow_cov=bad)
    T, residual = refine_motion(c, motion([0.8, -1.8, 0.6], [0.25, -0.05, 1.0]))
    assert np.isfinite(residual) and direction_error_deg(T[:3, 3], TRUTH[:3, 3]) < 0.1  # NaN weights would stop it at the start


def test_no_correspondences_with_a_covariance_give_no_distances():
    from tartanvo_ros.refinement import Correspondences

    empty = Correspondences(np.zeros((0, 3)), np.zeros((0, 3)), 300.0, np.zeros((3, 0)))
    assert sampson_distances(empty, TRUTH).shape == (0,)


@pytest.mark.parametrize("fx_over_fy", [1.0, 2.0])
def test_noise_weights_take_the_epipolar_normal_in_pixels(fx_over_fy):
    """Line l = (1, 1, 0) in normalised coordinates has the pixel normal (1/fx, 1/fy): with fx = 2 fy it points
    mostly along y, so a match noisy only along y weighs less than one noisy only along x."""
    from tartanvo_ros.refinement import FLOW_NOISE_FLOOR_PX, Correspondences, _noise_weights

    cov = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])  # point 0: noise along x only; point 1: along y only
    c = Correspondences(np.zeros((2, 3)), np.zeros((2, 3)), 300.0, cov, fx_over_fy)
    weights = _noise_weights(c, np.array([[1.0, 1.0], [1.0, 1.0], [0.0, 0.0]]))
    n = np.array([1.0, fx_over_fy]) / np.hypot(1.0, fx_over_fy)
    var = np.array([n[0] ** 2, n[1] ** 2]) + FLOW_NOISE_FLOOR_PX**2
    np.testing.assert_allclose(weights, np.sqrt(np.median(var) / var))
    assert (weights[0] > weights[1]) == (fx_over_fy > 1.0) and (weights[0] == weights[1]) == (fx_over_fy == 1.0)


def test_correspondences_carry_the_pixel_aspect_ratio():
    k = Intrinsics(fx=400.0, fy=200.0, cx=319.5, cy=223.5, width=640, height=448)
    c = correspondences_from_flow(np.zeros((2, 112, 160)), k, stride=8)
    assert c.fx_over_fy == 2.0 and c.every(2).fx_over_fy == 2.0 and c.focal_px == 300.0
