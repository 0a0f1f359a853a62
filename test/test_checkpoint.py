"""Checkpoint loading: official layout (prefix, legacy serialisation), project format, and every failure mode."""
from __future__ import annotations

import os

import pytest
import torch
from golden import deterministic_state_dict

from tartanvo_ros import load_checkpoint
from tartanvo_ros.checkpoint import ModelMetadata, build_model, save_checkpoint
from tartanvo_ros.errors import CheckpointError
from tartanvo_ros.network import DISMatcher, PWCDCNet


@pytest.fixture(scope="module")
def official_state():
    return deterministic_state_dict()


@pytest.fixture(scope="module")
def official_file(tmp_path_factory, official_state):
    path = tmp_path_factory.mktemp("ckpt") / "official.pkl"
    torch.save(official_state, path)
    return path


def assert_weights_equal(model, state):
    loaded = model.state_dict()
    assert set(loaded) == set(state)
    for key, value in state.items():
        assert torch.equal(loaded[key], value), key


def test_official_layout_loads_in_eval_mode(official_file, official_state):
    model = load_checkpoint(official_file)
    assert not model.training
    assert isinstance(model.flowNet, PWCDCNet)
    assert model.metadata.matcher == "network"
    assert model.metadata.trained_on.startswith("not recorded: a bare state dict")  # any weights in this layout
    assert_weights_equal(model, official_state)


@pytest.mark.parametrize("legacy", [False, True], ids=["zip", "legacy-pytorch-1.4"])
def test_official_layout_with_dataparallel_prefix(tmp_path, official_state, legacy):
    path = tmp_path / "module.pkl"
    torch.save({f"module.{k}": v for k, v in official_state.items()}, path, _use_new_zipfile_serialization=not legacy)
    assert_weights_equal(load_checkpoint(path), official_state)


@pytest.mark.parametrize("legacy", [False, True], ids=["zip", "legacy-pytorch-1.4"])
def test_official_layout_saved_from_a_gpu_loads_on_the_cpu(tmp_path, official_state, legacy, monkeypatch):
    """The released file was most likely saved from CUDA: its storages are tagged ``cuda:0``. Loading maps them to the
    CPU (on a machine without a GPU, where deserialising onto CUDA would fail)."""
    path = tmp_path / "gpu.pkl"
    with monkeypatch.context() as m:
        m.setattr(torch.serialization, "location_tag", lambda storage: "cuda:0")
        torch.save({f"module.{k}": v for k, v in official_state.items()}, path, _use_new_zipfile_serialization=not legacy)
    locations: list = []
    torch.load(path, weights_only=True, map_location=lambda storage, loc: locations.append(loc) or storage)
    assert set(locations) == {"cuda:0"}  # the file does name CUDA
    assert_weights_equal(load_checkpoint(path), official_state)


def test_model_contract_shapes(official_file):
    model = load_checkpoint(official_file)
    with torch.inference_mode():
        flow, pose = model(torch.rand(1, 3, 448, 640), torch.rand(1, 3, 448, 640), torch.rand(1, 2, 112, 160))
    assert flow.shape == (1, 2, 112, 160) and pose.shape == (1, 6)


def test_matcher_override_to_dis(official_file):
    model = load_checkpoint(official_file, matcher="dis")
    assert isinstance(model.flowNet, DISMatcher)
    assert model.metadata.matcher == "dis"


def test_dis_preset_override(official_file, tmp_path):
    meta = ModelMetadata(matcher="dis", pose_width=0.25, dis_preset="balanced")
    path = tmp_path / "ours.pt"
    save_checkpoint(build_model(meta), meta, path)
    model = load_checkpoint(path, dis_preset="balanced-sparse")
    assert model.flowNet.preset == "balanced-sparse" and model.metadata.dis_preset == "balanced-sparse"
    assert load_checkpoint(path).flowNet.preset == "balanced"
    assert load_checkpoint(official_file, matcher="dis", dis_preset="fast").flowNet.preset == "fast"
    for preset in ("fast", "medium"):  # "medium" is also the network file's (unused) metadata default
        with pytest.raises(CheckpointError, match="dis_preset applies to the DIS matcher"):
            load_checkpoint(official_file, dis_preset=preset)
    with pytest.raises(CheckpointError, match="dis_preset must be one of"):
        load_checkpoint(path, dis_preset="turbo")


def _save_modified(tmp_path, state, name):
    path = tmp_path / name
    torch.save(state, path)
    return path


def test_missing_key_is_named(tmp_path, official_state):
    state = dict(official_state)
    del state["flowPoseNet.voflow_rot.2.bias"]
    with pytest.raises(CheckpointError, match=r"1 missing key.*voflow_rot\.2\.bias"):
        load_checkpoint(_save_modified(tmp_path, state, "missing.pkl"))


def test_unexpected_key_is_named(tmp_path, official_state):
    state = {**official_state, "flowNet.extra.weight": torch.zeros(3)}
    with pytest.raises(CheckpointError, match=r"1 unexpected key.*flowNet\.extra\.weight"):
        load_checkpoint(_save_modified(tmp_path, state, "extra.pkl"))


def test_wrong_shape_is_named(tmp_path, official_state):
    state = {**official_state, "flowNet.conv1a.0.weight": torch.zeros(16, 3, 5, 5)}
    with pytest.raises(CheckpointError, match=r"shape mismatch.*conv1a\.0\.weight: file \(16, 3, 5, 5\)"):
        load_checkpoint(_save_modified(tmp_path, state, "shape.pkl"))


def test_missing_file(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pkl")


def test_non_checkpoint_files(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("hello, I am not a checkpoint\n")
    with pytest.raises(CheckpointError, match="cannot read|not a checkpoint"):
        load_checkpoint(text)
    tensor = _save_modified(tmp_path, torch.zeros(3), "tensor.pt")
    with pytest.raises(CheckpointError, match="not a checkpoint"):
        load_checkpoint(tensor)
    empty = tmp_path / "empty.pkl"
    empty.write_bytes(b"")
    with pytest.raises(CheckpointError, match="empty"):
        load_checkpoint(empty)


def test_truncated_file(tmp_path, official_file):
    data = official_file.read_bytes()
    cut = tmp_path / "truncated.pkl"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated|cannot read"):
        load_checkpoint(cut)


class _Exploit:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_malicious_pickle_is_refused_and_never_runs(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pkl"
    torch.save({"flowNet.conv1a.0.weight": _Exploit(str(marker))}, path)
    with pytest.raises(CheckpointError, match="refused"):
        load_checkpoint(path)
    assert not marker.exists()


def test_project_format_round_trip_fp16(tmp_path):
    meta = ModelMetadata(matcher="dis", pose_width=0.5, trained_on="unit test", source="test")
    torch.manual_seed(3)
    model = build_model(meta)
    path = tmp_path / "ours.pt"
    save_checkpoint(model, meta, path, half=True)
    loaded = load_checkpoint(path)
    assert isinstance(loaded.flowNet, DISMatcher)
    assert loaded.metadata.pose_width == 0.5 and loaded.metadata.trained_on == "unit test"
    for key, value in model.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[key], value.half().float())
    assert all(not k.startswith("flowNet.") for k in loaded.state_dict())
    with pytest.raises(CheckpointError, match="no matching-network weights"):
        load_checkpoint(path, matcher="network")


def test_project_format_architecture_mismatch_is_reported(tmp_path):
    meta = ModelMetadata(matcher="dis", pose_width=0.5)
    path = tmp_path / "ours.pt"
    save_checkpoint(build_model(meta), meta, path)
    raw = torch.load(path, weights_only=True)
    raw["metadata"]["pose_width"] = 1.0
    torch.save(raw, path)
    with pytest.raises(CheckpointError, match="shape mismatch"):
        load_checkpoint(path)


def test_metadata_rejects_a_flow_norm_the_network_is_not_built_for():
    from tartanvo_ros.checkpoint import ModelMetadata

    with pytest.raises(CheckpointError, match="flow_norm must be 20"):
        ModelMetadata(matcher="dis", pose_width=0.25, flow_norm=10.0)
    assert ModelMetadata(matcher="dis", pose_width=0.25).flow_norm == 20.0


def test_random_bytes_are_reported_as_not_a_checkpoint_not_as_unsafe_objects(tmp_path):
    junk = tmp_path / "junk.pkl"
    junk.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(CheckpointError, match="cannot read .*not a PyTorch checkpoint") as info:
        load_checkpoint(junk)
    assert "could run code" not in str(info.value)


def test_integer_tensors_in_place_of_float_weights_are_rejected(tmp_path):
    state = deterministic_state_dict()
    key = "flowPoseNet.voflow_rot.2.bias"
    state[key] = state[key].round().to(torch.int32)
    with pytest.raises(CheckpointError, match=r"integer or boolean tensors.*voflow_rot\.2\.bias \(torch\.int32\)"):
        load_checkpoint(_save_modified(tmp_path, state, "int.pkl"))


@pytest.mark.parametrize(
    "field,value,match",
    [("pose_width", -1.0, "no buildable model.*width"), ("dis_preset", "turbo", "no buildable model.*unknown DIS preset"),
     ("pose_std", ["a"] * 6, "invalid metadata"), ("matcher", "sift", "metadata.matcher must be one of")],
)
def test_bad_metadata_values_are_checkpoint_errors(tmp_path, field, value, match):
    model = build_model(ModelMetadata(matcher="dis", pose_width=0.25, dis_preset="balanced"))
    path = tmp_path / "model.pt"
    save_checkpoint(model, ModelMetadata(matcher="dis", pose_width=0.25, dis_preset="balanced"), path)
    payload = torch.load(path, weights_only=True)
    payload["metadata"][field] = value
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match=match):
        load_checkpoint(path)


def test_the_bundled_model_uses_the_dis_preset_its_stand_ins_assume():
    from tartanvo_ros.checkpoint import BUNDLED_DIS_PRESET, default_checkpoint_path

    assert load_checkpoint(default_checkpoint_path()).metadata.dis_preset == BUNDLED_DIS_PRESET
