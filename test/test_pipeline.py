"""VOSession plumbing: pairing, stamps, sizes, gaps, motion sources (random pose-net weights: no accuracy claims)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from tartanvo_ros.checkpoint import ModelMetadata, build_model
from tartanvo_ros.errors import InputError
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


def test_size_mismatch_and_bad_image(random_model):
    session = VOSession(random_model)
    with pytest.raises(InputError, match="752x480"):
        session.process(textured(shape=(240, 320)), 0, K752)
    with pytest.raises(InputError, match="uint8"):
        session.process(np.zeros((480, 752), np.uint8), 0, K752)
    assert not session.has_previous


def test_long_gap_restarts_pairing(random_model):
    session = VOSession(random_model, PipelineConfig(max_gap_ns=100_000_000))
    img = textured()
    session.process(img, 0, K752)
    assert session.process(img, 500_000_000, K752) is None  # gap of 0.5 s > 0.1 s
    assert session.process(img, 550_000_000, K752) is not None


@pytest.mark.parametrize("motion", ["refined", "essential"])
def test_geometric_motion_sources_run(random_model, motion):
    session = VOSession(random_model, PipelineConfig(motion=motion))
    img = textured(1)
    session.process(img, 0, K752)
    shifted = np.ascontiguousarray(np.roll(img, 2, axis=0))
    try:
        est = session.process(shifted, 1, K752)
    except InputError as exc:  # a pure image shift can be degenerate for E; it must then say so
        assert "essential matrix" in str(exc)
        return
    assert est is not None and np.all(np.isfinite(est.T_prev_curr))


def test_small_images_are_upscaled(random_model):
    session = VOSession(random_model)
    k = Intrinsics(200.0, 200.0, 159.5, 119.5, 320, 240)
    session.process(textured(shape=(240, 320)), 0, k)
    assert session.process(textured(shape=(240, 320)), 1, k) is not None


def test_invalid_config():
    with pytest.raises(InputError, match="motion must be one of"):
        PipelineConfig(motion="magic")
