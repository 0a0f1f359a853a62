"""VOSession plumbing: pairing, stamps, sizes, gaps, motion sources (random pose-net weights: no accuracy claims)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from tartanvo_ros.checkpoint import ModelMetadata, build_model
from tartanvo_ros.errors import InputError
from tartanvo_ros.network import DISMatcher
from tartanvo_ros.pipeline import PipelineConfig, VOSession
from tartanvo_ros.preprocess import Intrinsics

K752 = Intrinsics(458.654, 457.296, 367.215, 248.375, 752, 480)


@pytest.fixture(scope="module")
def random_model():
    torch.manual_seed(0)
    model = build_model(ModelMetadata(matcher="dis", pose_width=0.25, trained_on="random init (test)"))
    model.metadata = ModelMetadata(matcher="dis", pose_width=0.25)
    return model


def textured(seed: int = 0, shape=(480, 752)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (shape[0] // 8, shape[1] // 8), dtype=np.uint8)
    import cv2

    img = cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    return np.repeat(img[:, :, None], 3, axis=2)


def test_first_frame_gives_none_then_motions(random_model):
    session = VOSession(random_model)
    img = textured()
    assert session.process(img, 0, K752) is None
    est = session.process(np.roll(img, 3, axis=1), 50_000_000, K752)
    assert est is not None
    assert est.T_prev_curr.shape == (4, 4) and np.all(np.isfinite(est.T_prev_curr))
    assert np.linalg.norm(est.T_prev_curr[:3, 3]) == pytest.approx(1.0)
    assert 2.0 < est.flow_median_px < 4.0  # 3 px shift, measured by DIS on the 640x448 crop
    assert 0.0 <= est.texture_fraction <= 1.0 and est.inference_ms > 0


def test_backwards_and_repeated_stamps_are_rejected_without_losing_state(random_model):
    session = VOSession(random_model)
    img = textured()
    session.process(img, 100, K752)
    for bad in (100, 50):
        with pytest.raises(InputError, match="not after the previous"):
            session.process(img, bad, K752)
    assert session.process(img, 200, K752) is not None


def test_changed_intrinsics_or_image_size_restart_pairing(random_model):
    """No pair spans two camera models: frames prepared with other intrinsics or another size start a new pair."""
    import dataclasses

    session = VOSession(random_model)
    img = textured()
    assert session.process(img, 0, K752) is None
    assert session.process(np.roll(img, 2, axis=1), 50_000_000, K752) is not None
    assert session.process(np.roll(img, 4, axis=1), 100_000_000, dataclasses.replace(K752, fx=400.0)) is None
    assert session.process(np.roll(img, 6, axis=1), 150_000_000, dataclasses.replace(K752, fx=400.0)) is not None
    k640 = Intrinsics(400.0, 400.0, 319.5, 239.5, 640, 480)
    assert session.process(textured(shape=(480, 640)), 200_000_000, k640) is None
    assert session.process(textured(1, shape=(480, 640)), 250_000_000, k640) is not None


def test_size_mismatch_and_bad_image(random_model):
    session = VOSession(random_model)
    with pytest.raises(InputError, match="752x480"):
        session.process(textured(shape=(240, 320)), 0, K752)
    for bad in (np.zeros((480, 752), np.float32), np.zeros((480, 752, 4), np.uint8), np.zeros((480, 752, 3, 1), np.uint8)):
        with pytest.raises(InputError, match=r"\(H, W\) gray or \(H, W, 3\) BGR uint8"):
            session.process(bad, 0, K752)
    assert not session.has_previous


@pytest.mark.parametrize("matcher", ["dis", "network"])
def test_gray_frames_give_exactly_the_results_of_their_bgr_replicas(random_model, matcher):
    """A gray camera's (H, W) frames skip the gray -> BGR -> gray round trip without changing a bit."""
    torch.manual_seed(1)
    model = random_model if matcher == "dis" else build_model(ModelMetadata(matcher="network", pose_width=0.25))
    gray = textured(4)[:, :, 0]
    frames = [gray, np.ascontiguousarray(np.roll(gray, 3, axis=1))]
    results = []
    for as_bgr in (False, True):
        session = VOSession(model, PipelineConfig(motion="network" if matcher == "network" else "refined"))
        for i, frame in enumerate(frames):
            est = session.process(np.repeat(frame[:, :, None], 3, axis=2) if as_bgr else frame, i * 50_000_000, K752)
        results.append(est)
    np.testing.assert_array_equal(results[0].T_prev_curr, results[1].T_prev_curr)
    assert results[0].flow_median_px == results[1].flow_median_px
    assert results[0].texture_fraction == results[1].texture_fraction


def test_long_gap_restarts_pairing(random_model):
    session = VOSession(random_model, PipelineConfig(max_gap_ns=100_000_000))
    img = textured()
    session.process(img, 0, K752)
    assert session.process(img, 500_000_000, K752) is None  # gap of 0.5 s > 0.1 s
    assert session.process(img, 550_000_000, K752) is not None


@pytest.mark.parametrize("motion", ["refined", "essential"])
def test_geometric_motion_sources_find_a_forward_motion(random_model, motion):
    """A camera moving forward past a textured plane: both flow-geometric sources give the forward direction (the
    pose network's random weights do not matter to them)."""
    from node_harness import FX, H, W, forward_frames

    session = VOSession(random_model, PipelineConfig(motion=motion))
    k = Intrinsics(FX, FX, W / 2.0, H / 2.0, W, H)
    first, second = forward_frames(2, step_m=0.15)
    assert session.process(first, 0, k) is None
    est = session.process(second, 50_000_000, k)
    assert est is not None and np.all(np.isfinite(est.T_prev_curr))
    assert est.T_prev_curr[2, 3] > 0.95  # unit translation along optical +z


def test_the_essential_source_says_so_when_the_flow_has_no_essential_matrix(random_model):
    """Two identical frames: no parallax, so no essential matrix; the pair fails with that reason."""
    session = VOSession(random_model, PipelineConfig(motion="essential"))
    img = textured(1)
    session.process(img, 0, K752)
    with pytest.raises(InputError, match="essential matrix"):
        session.process(img.copy(), 1, K752)


def test_small_images_are_upscaled(random_model):
    session = VOSession(random_model)
    k = Intrinsics(200.0, 200.0, 159.5, 119.5, 320, 240)
    session.process(textured(shape=(240, 320)), 0, k)
    assert session.process(textured(shape=(240, 320)), 1, k) is not None


def test_invalid_config():
    with pytest.raises(InputError, match="motion must be one of"):
        PipelineConfig(motion="magic")


def _stream():
    """Frames of a camera panning 2 px per frame, with a repeated stamp, a wrong size and a long gap among them."""
    base = textured(2)
    items = [(i, np.ascontiguousarray(np.roll(base, 2 * i, axis=1)), i * 50_000_000, K752) for i in range(6)]
    items.insert(3, (99, base, 2 * 50_000_000, K752))  # repeated stamp: InputError, state kept
    items.insert(5, (98, textured(shape=(240, 320)), 3 * 50_000_000 + 1, K752))  # wrong size: InputError
    items.append((7, base, 5 * 50_000_000 + 2_000_000_000, K752))  # 2 s gap: restart (None)
    items.append((8, np.ascontiguousarray(np.roll(base, 4, axis=1)), 5 * 50_000_000 + 2_050_000_000, K752))
    return items


class _NaNAfterDarkDIS(DISMatcher):
    """DIS whose flow is NaN for pairs ending in a black frame (a matcher failure on a valid image)."""

    def decode(self, feats1, feats2):
        flow = super().decode(feats1, feats2)
        return flow * float("nan") if feats2[0].max() == 0 else flow


@pytest.fixture(scope="module")
def nan_model(random_model):
    import copy

    model = build_model(ModelMetadata(matcher="dis", pose_width=0.25))
    model.flowPoseNet.load_state_dict(random_model.flowPoseNet.state_dict())
    model.flowNet = _NaNAfterDarkDIS("balanced")
    model.metadata = copy.copy(random_model.metadata)
    return model


def _stream_with_black_frame():
    """``_stream`` with a black frame after tag 1: its flow is NaN, so its motion is rejected, yet it becomes the
    previous frame (the next pair runs from it)."""
    items = _stream()
    items.insert(2, (97, np.zeros((480, 752, 3), np.uint8), 50_000_000 + 25_000_000, K752))
    return items


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_pipelined_stages_give_the_results_of_process_in_order(nan_model, workers):
    from tartanvo_ros.pipeline import MotionEstimate, pipelined

    sequential = []
    session = VOSession(nan_model)
    for tag, img, stamp, k in _stream_with_black_frame():
        try:
            sequential.append((tag, session.process(img, stamp, k)))
        except InputError as exc:
            sequential.append((tag, exc))
    overlapped = list(pipelined(VOSession(nan_model), _stream_with_black_frame(), workers=workers))
    assert [t for t, _ in overlapped] == [t for t, _ in sequential]
    kinds = [type(r).__name__ for _, r in overlapped]
    assert kinds == [type(r).__name__ for _, r in sequential]
    assert kinds.count("InputError") == 3 and kinds.count("NoneType") == 2 and kinds.count("MotionEstimate") == 6
    assert "non-finite flow" in str(dict(sequential)[97])
    for (_, a), (_, b) in zip(sequential, overlapped):
        if isinstance(a, MotionEstimate):
            np.testing.assert_allclose(b.T_prev_curr, a.T_prev_curr, atol=1e-12)
            assert b.flow_median_px == a.flow_median_px
        elif isinstance(a, InputError):
            assert str(a) == str(b)


def test_a_pair_whose_flow_fails_still_makes_its_frame_the_previous_one(nan_model):
    session = VOSession(nan_model)
    img = textured()
    session.process(img, 0, K752)
    with pytest.raises(InputError, match="non-finite flow"):
        session.process(np.zeros_like(img), 50_000_000, K752)
    est = session.process(img, 100_000_000, K752)  # paired with the black frame: no texture to match, but finite
    assert est is not None and np.all(np.isfinite(est.T_prev_curr))


def test_dis_matcher_gives_each_thread_its_own_opencv_instance():
    import threading

    matcher = DISMatcher("balanced")
    seen = []
    thread = threading.Thread(target=lambda: seen.extend([matcher._dis(), matcher._dis()]))
    thread.start()
    thread.join()
    assert seen[0] is seen[1] and seen[0] is not matcher._dis() and matcher._dis() is matcher._dis()
    with pytest.raises(ValueError, match="unknown DIS preset"):
        DISMatcher("turbo")


@pytest.mark.parametrize("preset, stride, vr_iterations", [("balanced", 4, 5), ("balanced-sparse", 6, 5), ("balanced-lean", 6, 3)])
def test_our_dis_presets_are_opencvs_fast_preset_down_to_half_resolution_with_their_overrides(preset, stride, vr_iterations):
    from tartanvo_ros.network.matching import create_dis

    dis, fast = create_dis(preset), create_dis("fast")
    assert (dis.getFinestScale(), dis.getPatchStride(), dis.getVariationalRefinementIterations()) == (1, stride, vr_iterations)
    assert (dis.getPatchSize(), dis.getGradientDescentIterations()) == (fast.getPatchSize(), fast.getGradientDescentIterations())


def test_recommended_matching_workers(random_model):
    from tartanvo_ros.pipeline import MAX_DIS_WORKERS, recommended_matching_workers

    assert [recommended_matching_workers(random_model, n) for n in (1, 2, 16)] == [1, 2, MAX_DIS_WORKERS]
    network = build_model(ModelMetadata(matcher="network", pose_width=0.25))
    assert recommended_matching_workers(network, 16) == 1
    from tartanvo_ros.pipeline import pipelined

    with pytest.raises(InputError, match="at least one matching worker"):
        next(pipelined(VOSession(random_model), _stream(), workers=0))


def test_pipelined_reraises_an_unexpected_error_of_the_matching_stage(random_model):
    from tartanvo_ros.pipeline import pipelined

    def frames():
        yield 0, textured(), 0, K752
        raise RuntimeError("camera unplugged")

    results = pipelined(VOSession(random_model), frames())
    assert next(results) == (0, None)
    with pytest.raises(RuntimeError, match="camera unplugged"):
        next(results)


class _FailingDIS(DISMatcher):
    """DIS whose third pair raises (a matcher bug, not a bad input)."""

    def __init__(self) -> None:
        super().__init__("balanced")
        self.calls = 0

    def decode(self, feats1, feats2):
        self.calls += 1
        if self.calls == 3:
            raise RuntimeError("matcher exploded")
        return super().decode(feats1, feats2)


@pytest.mark.parametrize("workers", [1, 2])
def test_pipelined_reraises_an_unexpected_error_of_a_flow_worker_in_order(random_model, workers):
    import copy

    from tartanvo_ros.pipeline import MotionEstimate, pipelined

    model = build_model(ModelMetadata(matcher="dis", pose_width=0.25))
    model.flowPoseNet.load_state_dict(random_model.flowPoseNet.state_dict())
    model.flowNet = _FailingDIS()
    model.metadata = copy.copy(random_model.metadata)
    base = textured(5)
    frames = [(i, np.ascontiguousarray(np.roll(base, 2 * i, axis=1)), i * 50_000_000, K752) for i in range(6)]
    results = pipelined(VOSession(model), frames, workers=workers)
    assert next(results) == (0, None)
    assert [isinstance(next(results)[1], MotionEstimate) for _ in range(2)] == [True, True]
    with pytest.raises(RuntimeError, match="matcher exploded"):
        next(results)


def test_recommended_threads_follow_the_matcher(random_model):
    from tartanvo_ros.checkpoint import build_model
    from tartanvo_ros.pipeline import recommended_torch_threads

    assert recommended_torch_threads(random_model, cpu_count=8) == 1
    assert recommended_torch_threads(build_model(ModelMetadata(matcher="network", pose_width=0.25)), cpu_count=8) == 8


def test_recommended_opencv_threads(random_model):
    from tartanvo_ros.pipeline import MAX_DIS_WORKERS, recommended_opencv_threads

    # one single-threaded DIS flow per core while they fill the cores; beyond MAX_DIS_WORKERS cores, OpenCV's default
    assert [recommended_opencv_threads(random_model, n) for n in (1, 2, MAX_DIS_WORKERS)] == [1, 1, 1]
    assert recommended_opencv_threads(random_model, MAX_DIS_WORKERS + 1) is None
    assert recommended_opencv_threads(build_model(ModelMetadata(matcher="network", pose_width=0.25)), 2) is None


def test_precision_is_checked(random_model):
    with pytest.raises(InputError, match="precision"):
        PipelineConfig(precision="fp16")
    with pytest.raises(InputError, match="DIS matcher"):
        VOSession(random_model, PipelineConfig(precision="bf16"))


def test_bf16_matching_network_gives_a_finite_motion_near_fp32():
    from tartanvo_ros.checkpoint import build_model

    torch.manual_seed(0)
    model = build_model(ModelMetadata(matcher="network", pose_width=0.25))
    img = textured(3)
    results = {}
    for precision in ("fp32", "bf16"):
        session = VOSession(model, PipelineConfig(motion="network", precision=precision))
        session.process(img, 0, K752)
        results[precision] = session.process(np.ascontiguousarray(np.roll(img, 2, axis=1)), 50_000_000, K752)
    assert np.all(np.isfinite(results["bf16"].T_prev_curr))
    assert results["bf16"].flow_median_px == pytest.approx(results["fp32"].flow_median_px, rel=0.1, abs=0.05)


@pytest.mark.parametrize("step, textured_columns", [(16, 0), (17, 2), (40, 2)])
def test_texture_fraction_counts_pixels_whose_gradient_exceeds_the_threshold(step, textured_columns):
    """A vertical step edge of ``step`` grey levels: a gradient of step/2 per pixel on the two columns beside it
    (Sobel, normalised by its gain of 8) is textured only above TEXTURE_GRADIENT_THRESHOLD (8) grey levels/px."""
    from tartanvo_ros.pipeline import TEXTURE_GRADIENT_THRESHOLD, texture_fraction

    assert TEXTURE_GRADIENT_THRESHOLD == 8.0
    gray = np.full((24, 32), 100, np.uint8)
    gray[:, 16:] += step
    assert texture_fraction(gray) == pytest.approx(textured_columns / 32)


@pytest.mark.parametrize("motion", ["refined", "network"])
def test_a_pair_carries_the_flow_covariance_of_its_previous_frame(random_model, motion):
    """The refinement weights the flow by the texture of the frame it is measured from (the previous one)."""
    from tartanvo_ros.refinement import flow_covariance

    session = VOSession(random_model, PipelineConfig(motion=motion))
    first, second = textured(4)[:, :, 0], textured(5)[:, :, 0]
    assert session.admit(first, 0, K752) is None
    pending = session.admit(second, 50_000_000, K752)
    assert pending is not None
    pair = session.flow(pending)
    if motion == "network":  # nothing refines: not computed
        assert pending.prev_gray is None and pair.prev_flow_cov is None
        return
    prev_gray = np.ascontiguousarray(first[16:464, 56:696])  # the 640x448 centre crop of the 752x480 frame
    np.testing.assert_array_equal(pending.prev_gray, prev_gray)
    np.testing.assert_array_equal(pair.prev_flow_cov, flow_covariance(prev_gray, (112, 160)))
    assert not np.array_equal(pair.prev_flow_cov, flow_covariance(pending.gray, (112, 160)))


def test_integrator_keeps_the_chained_rotation_orthonormal():
    """Thousands of steps with slightly non-orthonormal rotations (rounding) still give a rotation in SO(3)."""
    from tartanvo_ros.geometry import make_transform, matrix_from_rotvec
    from tartanvo_ros.pipeline import TrajectoryIntegrator

    step = make_transform(matrix_from_rotvec([0.01, -0.02, 0.03]), [0.0, 0.0, 1.0])
    step[:3, :3] *= 1.0 + 1e-8  # a rotation that is off by far more than rounding
    integrator = TrajectoryIntegrator()
    for _ in range(2000):
        T_odom_base, _ = integrator.step(step, 0.1)
    rotation = T_odom_base[:3, :3]
    assert np.abs(rotation.T @ rotation - np.eye(3)).max() < 1e-8
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-8)


def test_a_dis_model_can_be_deep_copied_and_pickled(random_model):
    """The per-thread DIS instances are not part of the state: copies match with their own."""
    import copy
    import pickle

    img = textured()[:448, :640, 0].copy()
    pair = ([img], [np.ascontiguousarray(np.roll(img, 2, axis=1))])
    flows = [m.flowNet.decode(*pair) for m in (random_model, copy.deepcopy(random_model), pickle.loads(pickle.dumps(random_model)))]
    assert torch.equal(flows[0], flows[1]) and torch.equal(flows[0], flows[2])


def test_a_rejected_frame_between_two_good_ones_keeps_their_pair(random_model):
    """An unusable frame (here a strip that cannot be upscaled to 640x448) leaves the state as it was."""
    session = VOSession(random_model)
    img = textured()
    assert session.process(img, 0, K752) is None
    with pytest.raises(InputError, match="upscaled"):
        session.process(np.zeros((1, 8000, 3), np.uint8), 50_000_000, Intrinsics(250.0, 250.0, 3999.5, 0.0, 8000, 1))
    assert session.process(np.roll(img, 2, axis=1), 100_000_000, K752) is not None


def test_the_refinement_also_starts_from_the_previous_pairs_motion_when_the_pairs_are_consecutive(random_model, monkeypatch):
    """Constant velocity as a third start: the last refined motion, but only for the pair that begins at its frame
    (not after a reset, a gap or a rejected pair's frame)."""
    import tartanvo_ros.pipeline as pipeline_module

    calls = []
    real_refine = pipeline_module.refine_motion

    def recording_refine(c, T_init, iterations=8, extra_starts=()):
        calls.append([np.array(s) for s in extra_starts])
        return real_refine(c, T_init, iterations, extra_starts=extra_starts)

    monkeypatch.setattr(pipeline_module, "refine_motion", recording_refine)
    session = VOSession(random_model)
    img = textured(6)
    frames = [np.ascontiguousarray(np.roll(img, 3 * i, axis=1)) for i in range(6)]

    def previous_motion_among_starts(est):
        return any(np.array_equal(s, est.T_prev_curr) for s in calls[-1])

    session.process(frames[0], 0, K752)
    first = session.process(frames[1], 50_000_000, K752)
    assert not previous_motion_among_starts(first)  # nothing before it
    second = session.process(frames[2], 100_000_000, K752)
    assert previous_motion_among_starts(first)
    session.reset()
    session.process(frames[3], 150_000_000, K752)
    session.process(frames[4], 200_000_000, K752)
    assert not previous_motion_among_starts(second)
    gap = 200_000_000 + session.config.max_gap_ns + 1
    assert session.process(frames[5], gap, K752) is None  # pairing restarts: no pair, no refinement
    session.process(frames[4], gap + 50_000_000, K752)
    assert len(calls) == 4 and all(len(starts) <= 1 for starts in (calls[0], calls[2], calls[3]))
    assert len(calls[1]) >= 1 and np.array_equal(calls[1][-1], first.T_prev_curr)
