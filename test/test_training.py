"""Training code: RCR consistency, loss invariances, determinism, a falling loss and the CLI smoke run."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from tartanvo_ros.geometry import R_TARTAN_OPTICAL, make_transform, matrix_from_rotvec
from tartanvo_ros.preprocess import Intrinsics, intrinsics_layer
from tartanvo_ros.training.flow import augment_flow, flow_from_depth, parallax_px, rotation_flow
from tartanvo_ros.training.loss import plain_loss, pose_target, up_to_scale_loss
from tartanvo_ros.training.rcr import CropResize, apply_crop_resize, random_crop_resize

ROOT = Path(__file__).resolve().parents[1]
K = Intrinsics(300.0, 310.0, 331.0, 214.0, 640, 448)
PLANE_N = np.array([0.15, -0.25, 1.0])
PLANE_D = 3.0  # plane n . p = d in camera 1 (metres)


def plane_depth(k: Intrinsics) -> np.ndarray:
    """Optical depth (m) of the plane at the quarter cells of camera ``k``."""
    layer = intrinsics_layer(k).astype(np.float64)
    return PLANE_D / (PLANE_N[0] * layer[0] + PLANE_N[1] * layer[1] + PLANE_N[2])


def motion(rotvec_deg: "tuple[float, float, float]", t: "tuple[float, float, float]") -> np.ndarray:
    return make_transform(matrix_from_rotvec(np.radians(rotvec_deg)), t)


def test_flow_from_depth_matches_a_homography() -> None:
    T = motion((1.0, -2.0, 0.5), (0.05, -0.02, 0.1))
    flow, valid = flow_from_depth(K, plane_depth(K), T)
    assert valid.all()
    kk = np.array([[K.fx, 0, K.cx], [0, K.fy, K.cy], [0, 0, 1.0]])
    R21, t21 = T[:3, :3].T, -T[:3, :3].T @ T[:3, 3]
    H = kk @ (R21 + np.outer(t21, PLANE_N / PLANE_D)) @ np.linalg.inv(kk)
    ys, xs = np.mgrid[0:112, 0:160] * 4.0 + 1.5  # full-resolution pixel centres of the quarter cells
    p = np.stack([xs, ys, np.ones_like(xs)], -1) @ H.T
    expected = np.stack([p[..., 0] / p[..., 2] - xs, p[..., 1] / p[..., 2] - ys])
    np.testing.assert_allclose(flow, expected, atol=1e-3)


def test_rcr_flow_equals_flow_rendered_with_the_cropped_intrinsics() -> None:
    T = motion((0.8, 1.5, -0.4), (0.03, 0.01, 0.08))
    flow, _ = flow_from_depth(K, plane_depth(K), T)
    layer = intrinsics_layer(K)
    crop = CropResize(1.7, 1.8, 101.3, 63.7)
    new_flow, new_layer = apply_crop_resize(torch.from_numpy(flow)[None].double(), torch.from_numpy(layer)[None].double(), [crop])
    k2 = crop.apply_to_intrinsics(K)
    expected_flow, _ = flow_from_depth(k2, plane_depth(k2), T)
    np.testing.assert_allclose(new_layer[0].numpy(), intrinsics_layer(k2), atol=1e-5)
    err = np.abs(new_flow[0].numpy() - expected_flow)
    assert err.max() < 0.05, f"RCR flow differs from re-rendered flow by {err.max():.3f} px"
    # the scaling of the flow values matters: without it the error is large
    unscaled = new_flow[0].numpy() / np.array([crop.sx, crop.sy])[:, None, None]
    assert np.abs(unscaled - expected_flow).max() > 1.0


def test_random_crops_stay_inside_the_image() -> None:
    rng = np.random.default_rng(3)
    layer = torch.from_numpy(intrinsics_layer(K))[None].double()
    for _ in range(50):
        crop = random_crop_resize(rng, (1.0, 2.5), 0.1, 1.0)
        _, new_layer = apply_crop_resize(torch.zeros(1, 2, 112, 160, dtype=torch.float64), layer, [crop])
        np.testing.assert_allclose(new_layer[0].numpy(), intrinsics_layer(crop.apply_to_intrinsics(K)), atol=1e-5)


def test_pose_target_is_in_the_tartanair_frame() -> None:
    forward = pose_target(make_transform(np.eye(3), (0.0, 0.0, 0.13)))  # optical z = TartanAir x
    np.testing.assert_allclose(forward, [1, 0, 0, 0, 0, 0], atol=1e-12)
    yaw = pose_target(make_transform(matrix_from_rotvec((0.0, 0.013, 0.0)), np.zeros(3)))  # about optical y
    np.testing.assert_allclose(yaw, [0, 0, 0, 0, 0, 1], atol=1e-9)
    assert np.allclose(R_TARTAN_OPTICAL @ [0, 1, 0], [0, 0, 1])


def test_up_to_scale_loss_is_invariant_to_translation_scale() -> None:
    g = torch.Generator().manual_seed(0)
    pred, target = torch.randn(16, 6, generator=g), torch.randn(16, 6, generator=g)
    w = torch.rand(16, generator=g)
    scaled_pred, scaled_target = pred.clone(), target.clone()
    scaled_pred[:, :3] *= 0.2
    scaled_target[:, :3] *= 3.7
    for a, b in zip(up_to_scale_loss(pred, target, w), up_to_scale_loss(scaled_pred, scaled_target, w)):
        assert torch.allclose(a, b, atol=1e-6)
    assert not torch.allclose(plain_loss(pred, target, w)[0], plain_loss(scaled_pred, scaled_target, w)[0])


def test_parallax_of_a_pure_rotation_is_zero() -> None:
    T = motion((2.0, -1.0, 0.5), (0.0, 0.0, 0.0))
    flow, valid = flow_from_depth(K, plane_depth(K), T)
    np.testing.assert_allclose(flow, rotation_flow(K, T[:3, :3]), atol=1e-4)
    assert parallax_px(flow, K, T[:3, :3], valid) < 1e-4
    T[:3, 3] = (0.1, 0.0, 0.0)
    flow, valid = flow_from_depth(K, plane_depth(K), T)
    assert parallax_px(flow, K, T[:3, :3], valid) > 5.0


def test_flow_augmentation_is_deterministic_and_bounded() -> None:
    flow, _ = flow_from_depth(K, plane_depth(K), motion((1, 1, 0), (0.02, 0, 0.05)))
    a = augment_flow(flow, np.random.default_rng(5))
    b = augment_flow(flow, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    assert np.median(np.abs(a - flow)) < 1.0
    np.testing.assert_array_equal(augment_flow(flow, np.random.default_rng(5), strength=0.0), flow)


def _plane_batch(seed: int, n: int) -> "tuple[torch.Tensor, torch.Tensor, torch.Tensor]":
    """Stand-in data: plane-induced flow of random motions (inputs, targets, weights)."""
    rng = np.random.default_rng(seed)
    xs, ys, ws = [], [], []
    for _ in range(n):
        T = motion(tuple(rng.uniform(-3, 3, 3)), tuple(rng.uniform(-0.1, 0.1, 3)))
        flow, _ = flow_from_depth(K, plane_depth(K), T)
        xs.append(np.concatenate([flow / 20.0, intrinsics_layer(K)]))
        ys.append(pose_target(T))
        ws.append(1.0)
    return torch.tensor(np.stack(xs)).float(), torch.tensor(np.stack(ys)).float(), torch.tensor(ws)


@pytest.fixture()
def one_thread():
    """Run with one intra-op thread (two threads thrash badly on a loaded two-core machine)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_loss_falls_on_a_fixed_batch(one_thread: None) -> None:
    from tartanvo_ros.network import VOFlowRes

    torch.manual_seed(0)
    net = VOFlowRes(width=0.125)
    x, y, w = _plane_batch(0, 8)
    opt = torch.optim.Adam(net.parameters(), lr=2e-3)
    losses = []
    for _ in range(60):
        lt, lr = up_to_scale_loss(net(x), y, w)
        opt.zero_grad()
        (lt + lr).backward()
        opt.step()
        losses.append((lt + lr).item())
    late = float(np.mean(losses[-5:]))
    assert late < 0.9 * losses[0], f"loss went {losses[0]:.3f} -> {late:.3f}"


@pytest.fixture(scope="module")
def smoke_config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("train_smoke")
    raw = yaml.safe_load((ROOT / "config" / "train_smoke.yaml").read_text())
    raw["out_dir"] = str(tmp / "run")
    raw["pool"]["dir"] = str(tmp / "pool")
    path = tmp / "smoke.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def test_smoke_training_writes_a_loadable_checkpoint(smoke_config: Path, one_thread: None) -> None:
    from tartanvo_ros.checkpoint import load_checkpoint
    from tartanvo_ros.network import DISMatcher
    from tartanvo_ros.training.cli import main
    from tartanvo_ros.training.config import load_config

    export = smoke_config.parent / "exported.pt"
    assert main(["--config", str(smoke_config), "--export", str(export)]) == 0
    config = load_config(smoke_config)
    model = load_checkpoint(export)
    assert isinstance(model.flowNet, DISMatcher)
    meta = model.metadata
    assert meta.matcher == "dis" and meta.pose_width == config.pose_width
    assert "synthetic" in meta.trained_on and meta.training["step"] >= 1
    history = (Path(config.out_dir) / "history.jsonl").read_text().splitlines()
    assert len(history) == config.train.steps // config.train.val_every
    with torch.inference_mode():
        pose = model.pose_from_flow(torch.zeros(1, 2, 112, 160), torch.from_numpy(intrinsics_layer(K))[None])
    assert torch.isfinite(pose).all()


def test_batches_and_initial_weights_are_deterministic(smoke_config: Path) -> None:
    from tartanvo_ros.training.config import load_config
    from tartanvo_ros.training.pool import load_pool
    from tartanvo_ros.training.trainer import Sources, make_pose_net, training_batch

    config = load_config(smoke_config)  # pools exist: made by the smoke test (module fixture order)
    sources = Sources(load_pool(config.pool_dir("train")), load_pool(config.pool_dir("exact")))
    a, b, c = (training_batch(s, config, sources) for s in (3, 3, 4))
    assert torch.equal(a.inputs, b.inputs) and torch.equal(a.target, b.target)
    assert not torch.equal(a.inputs, c.inputs)
    sa, sb = make_pose_net(config).state_dict(), make_pose_net(config).state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_an_interrupted_run_resumes_to_the_same_weights(smoke_config: Path, one_thread: None, tmp_path: Path) -> None:
    from dataclasses import replace

    from tartanvo_ros.training.config import load_config
    from tartanvo_ros.training.trainer import train

    base = load_config(smoke_config)  # pools exist: made by the smoke test (module fixture order)
    straight = replace(base, out_dir=str(tmp_path / "straight"))
    resumed = replace(base, out_dir=str(tmp_path / "resumed"))
    train(straight)
    train(resumed, max_new_steps=2)
    assert torch.load(Path(resumed.out_dir) / "resume.pt", weights_only=True)["step"] == 2
    train(resumed)
    a = torch.load(Path(straight.out_dir) / "resume.pt", weights_only=True)
    b = torch.load(Path(resumed.out_dir) / "resume.pt", weights_only=True)
    assert a["step"] == b["step"] == base.train.steps
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])


def test_a_refused_resume_leaves_the_folder_config_of_its_checkpoints(smoke_config: Path, one_thread: None,
                                                                      tmp_path: Path) -> None:
    import json
    from dataclasses import replace

    from tartanvo_ros.training.config import load_config
    from tartanvo_ros.training.trainer import train

    base = load_config(smoke_config)
    run = replace(base, out_dir=str(tmp_path / "run"))
    train(run, max_new_steps=1)
    written = (Path(run.out_dir) / "config.json").read_text()
    other = replace(run, train=replace(run.train, lr=run.train.lr * 10))
    with pytest.raises(ValueError, match="other settings"):
        train(other)
    assert (Path(run.out_dir) / "config.json").read_text() == written
    assert json.loads(written)["train"]["lr"] == run.train.lr


def test_validation_reports_a_collapsed_network(smoke_config: Path) -> None:
    """A network answering every pair alike has a prediction spread of 0 and is named by ``collapsed_sets``."""
    from tartanvo_ros.training.config import load_config
    from tartanvo_ros.training.trainer import Batch, collapsed_sets, validate

    gen = torch.Generator().manual_seed(0)
    sets = {"val": Batch(torch.randn(16, 4, generator=gen), torch.randn(16, 6, generator=gen), torch.ones(16))}
    config = load_config(smoke_config)
    constant = torch.nn.Linear(4, 6)
    torch.nn.init.zeros_(constant.weight)
    metrics = validate(constant, sets, config)
    assert metrics["val/pred_spread"] == pytest.approx(0.0, abs=1e-9) and collapsed_sets(metrics) == ["val"]
    metrics = validate(torch.nn.Linear(4, 6), sets, config)
    assert metrics["val/pred_spread"] > 0.1 and collapsed_sets(metrics) == []


def test_a_fresh_run_in_an_old_folder_starts_a_new_history(smoke_config: Path, one_thread: None, tmp_path: Path) -> None:
    from dataclasses import replace

    from tartanvo_ros.training.config import load_config
    from tartanvo_ros.training.trainer import train

    run = replace(load_config(smoke_config), out_dir=str(tmp_path / "run"))
    train(run)
    history = (Path(run.out_dir) / "history.jsonl").read_text()
    assert history
    (Path(run.out_dir) / "resume.pt").unlink()  # the next call is a fresh run in the same folder
    train(run)
    assert (Path(run.out_dir) / "history.jsonl").read_text().count("\n") == history.count("\n")


def test_a_non_finite_batch_is_skipped_and_never_reaches_the_weights(smoke_config: Path, one_thread: None, tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """One NaN in one batch: that step is skipped (logged), the weights stay finite; a run of them stops training."""
    from dataclasses import replace

    from tartanvo_ros.training import trainer
    from tartanvo_ros.training.config import load_config

    run = replace(load_config(smoke_config), out_dir=str(tmp_path / "run"))  # pools exist (smoke test first)
    clean = trainer.training_batch

    def poisoned(step: int, config: object, sources: object) -> trainer.Batch:
        batch = clean(step, config, sources)
        if step == 1 or always:
            batch.inputs[0, 0, 0, 0] = float("nan")
        return batch

    always = False
    monkeypatch.setattr(trainer, "training_batch", poisoned)
    lines: list = []
    trainer.train(run, log=lines.append, max_new_steps=3)
    state = torch.load(Path(run.out_dir) / "resume.pt", weights_only=True)
    assert state["step"] == 3 and all(torch.isfinite(v).all() for v in state["model"].values())
    assert sum("step 1: loss nan" in line and "the batch is skipped" in line for line in lines) == 1
    history = [json.loads(line) for line in (Path(run.out_dir) / "history.jsonl").read_text().splitlines()]
    assert [r["step"] for r in history] == [2]  # the skipped step 1 did not skip the validation at step 2
    always = True
    monkeypatch.setattr(trainer, "MAX_NONFINITE_STEPS", 2)
    always_dir = tmp_path / "always"
    with pytest.raises(FloatingPointError, match="2 batches in a row .* resume.pt holds the weights from before them"):
        trainer.train(replace(run, out_dir=str(always_dir)), log=lines.append)
    first = trainer.make_pose_net(run).state_dict()  # never stepped: the initial weights
    saved = torch.load(always_dir / "resume.pt", weights_only=True)
    assert saved["step"] == 2 and all(torch.equal(saved["model"][k], first[k]) for k in first)


def test_a_fresh_run_keeps_an_older_best_aside_and_export_needs_its_own(smoke_config: Path, one_thread: None, tmp_path: Path) -> None:
    """best.pt of an earlier run in the folder is not exported as this run's (it becomes best.previous.pt); a run that
    never validated exports nothing (exit 1, one line)."""
    from tartanvo_ros.training.cli import main

    raw = yaml.safe_load(smoke_config.read_text())
    raw["out_dir"] = str(tmp_path / "run")
    first = tmp_path / "first.yaml"
    first.write_text(yaml.safe_dump(raw))
    assert main(["--config", str(first)]) == 0
    assert (tmp_path / "run" / "best.pt").is_file()
    (tmp_path / "run" / "resume.pt").unlink()  # the next call is a fresh run in the same folder
    raw["train"]["max_minutes"] = 1e-9  # stopped before its first step: it never validates
    second = tmp_path / "second.yaml"
    second.write_text(yaml.safe_dump(raw))
    export = tmp_path / "exported.pt"
    earlier = (tmp_path / "run" / "best.pt").read_bytes()
    assert main(["--config", str(second), "--export", str(export)]) == 1
    assert not (tmp_path / "run" / "best.pt").exists() and not export.exists()
    assert (tmp_path / "run" / "best.previous.pt").read_bytes() == earlier  # kept, under another name


def test_a_diverged_run_is_one_line_and_exit_1(smoke_config: Path, one_thread: None, tmp_path: Path, capsys,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    from tartanvo_ros.training import trainer
    from tartanvo_ros.training.cli import main

    clean = trainer.training_batch

    def poisoned(step: int, config: object, sources: object) -> trainer.Batch:
        batch = clean(step, config, sources)
        batch.inputs[0, 0, 0, 0] = float("nan")
        return batch

    monkeypatch.setattr(trainer, "training_batch", poisoned)
    monkeypatch.setattr(trainer, "MAX_NONFINITE_STEPS", 3)
    capsys.readouterr()
    assert main(["--config", str(smoke_config), "--out-dir", str(tmp_path / "run")]) == 1
    errors = [line for line in capsys.readouterr().err.splitlines() if "error:" in line]
    assert len(errors) == 1 and "3 batches in a row gave a non-finite loss or gradient" in errors[0]
    # the validation at step 2 (val_every 2) still ran before the stop at step 3
    history = [json.loads(line) for line in (tmp_path / "run" / "history.jsonl").read_text().splitlines()]
    assert [r["step"] for r in history] == [2] and history[0]["train_loss_t"] is None


def test_the_ablation_table_shows_missing_losses_and_failed_variants() -> None:
    from tartanvo_ros.training.ablation import table

    metrics = {f"{split}/{key}": 0.5 for split in ("exact_rcr", "exact_full")
               for key in ("updir_t", "loss_r", "rot_err_deg_median")}
    text = table({"a": {"step": 250, "train_loss_t": None, "train_loss_r": 0.25, **metrics},
                  "b": {"failed": "20 batches in a row gave a non-finite loss"}})
    rows = text.splitlines()[2:]
    assert rows[0] == "| a | 250 | n/a | 0.250 | 0.500 / 0.500 / 0.500 | 0.500 / 0.500 / 0.500 |"
    assert rows[1].startswith("| b | x (20 batches in a row") and len(rows) == 2


def test_validation_scenes_must_not_be_training_scenes(smoke_config: Path, tmp_path: Path) -> None:
    from tartanvo_ros.training.config import load_config

    raw = yaml.safe_load(smoke_config.read_text())
    raw["data"]["val_scenes"] = {"room": [100, 0]}  # room 0 is a training scene
    path = tmp_path / "leak.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ValueError, match=r"val_scenes must not include training scenes, both have \[\('room', 0\)\]"):
        load_config(path)


def test_history_trim_keeps_records_up_to_the_step_and_drops_a_line_cut_short(tmp_path: Path) -> None:
    from tartanvo_ros.training.trainer import _trim_history

    path = tmp_path / "history.jsonl"
    path.write_text('{"step": 200, "val_loss": 1.0}\n{"step": 400, "val_loss": 0.9}\n{"step": 60')
    _trim_history(path, 200)
    assert path.read_text() == '{"step": 200, "val_loss": 1.0}\n'
    _trim_history(path, 0)
    assert path.read_text() == ""
