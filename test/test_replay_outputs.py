"""Which folders the harness writes into and replaces, what batch mode keeps, naming, interrupted replacement, --help."""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from replay_support import camera_oracle, offset_args, random_checkpoint, recordings, small_euroc_spec  # noqa: F401
from tartanvo_ros.evaluation.io import read_tum
from tartanvo_ros.replay import compare
from tartanvo_ros.replay.cli import _unique_names, main, replay_parser
from tartanvo_ros.replay.compare import write_comparison
from tartanvo_ros.replay.errors import GroundTruthError, NoOverlapError, OutputError, RecordingError
from tartanvo_ros.replay.harness import GroundTruthOptions, offline_runner, replay
from tartanvo_ros.replay.results import check_comparison_folder, check_replaceable, staged_dir
from tartanvo_ros.synthetic.euroc import EUROC_T_BS_CAM0

OFFSET = [str(v) for v in offset_args(EUROC_T_BS_CAM0)]


def _error_line(code: int, expected: int, capsys: pytest.CaptureFixture[str]) -> str:
    """The single ``tartanvo-replay: error:`` line of a CLI run that exited with ``expected``."""
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == expected, err
    assert len(lines) == 1 and lines[0].startswith("tartanvo-replay: error: "), err
    return lines[0]


def _make(folder: Path, names: list[str]) -> Path:
    """``folder`` holding ``names`` (a trailing ``/``: a subfolder, else a small file; ``a/b``: inside ``a``)."""
    folder.mkdir(parents=True)
    for name in names:
        if name.endswith("/"):
            (folder / name).mkdir(parents=True)
        else:
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            (folder / name).write_text("x")
    return folder


def _oracle_run(recording: Path, out: Path) -> dict:
    """A scored replay of ``recording`` (a EuRoC folder) into ``out`` with the exact motion."""
    return replay(recording, out, offline_runner(camera_oracle(small_euroc_spec())))


@pytest.mark.parametrize("names, ok", [
    ([], True),
    (["metrics.json", "summary.md", "estimate_tum.txt", "groundtruth_tum.txt", "trajectory.png", "bag/"], True),
    (["failure.json"], True),
    (["summary.md", "bag/"], False),  # no metrics.json nor failure.json
    (["metrics.json", "rec.mcap"], False),  # an input next to a results file
    (["comparison.md", "recA/"], False),  # a comparison folder
    (["failure.json", ".hidden"], False),
])
def test_a_single_run_replaces_only_its_own_results_folder(tmp_path, names, ok):
    folder = _make(tmp_path / "out", names)
    if ok:
        check_replaceable(folder)
    else:
        with pytest.raises(OutputError, match="refusing to replace .* not a tartanvo-replay results folder"):
            check_replaceable(folder)


def test_a_replay_never_deletes_the_input_next_to_a_metrics_file(recordings, tmp_path):
    """``tartanvo-replay D/rec.mcap --out D`` with some metrics.json in D: refused, the recording stays."""
    folder = tmp_path / "D"
    folder.mkdir()
    bag = folder / "rec.mcap"
    shutil.copy(next(recordings["mcap"].glob("*.mcap")), bag)
    (folder / "metrics.json").write_text("{}")
    with pytest.raises(OutputError, match="refusing to replace"):
        replay(bag, folder, offline_runner(camera_oracle(small_euroc_spec())), gt=GroundTruthOptions(offset=EUROC_T_BS_CAM0))
    assert sorted(p.name for p in folder.iterdir()) == ["metrics.json", "rec.mcap"]
    assert bag.read_bytes() == next(recordings["mcap"].glob("*.mcap")).read_bytes()


def test_a_single_run_does_not_replace_a_comparison_folder(recordings, tmp_path):
    out = tmp_path / "cmp"
    metrics = _oracle_run(recordings["euroc_folder"], out / "euroc")
    write_comparison(out, {"euroc": {"oracle": metrics}})
    with pytest.raises(OutputError, match="refusing to replace"):
        _oracle_run(recordings["euroc_folder"], out)
    assert sorted(p.name for p in out.iterdir()) == ["comparison.md", "euroc"]


@pytest.mark.parametrize("names, fragment", [
    (None, None),
    ([], None),
    (["comparison.md", "recA/", "recB/", ".recA.tmp-0123/", ".comparison.md.01.tmp"], None),
    (["recA/"], "(no comparison.md, and not every folder in it holds results of this harness)"),
    # a batch or a score run interrupted before its comparison.md: only results folders, so it may go on
    (["recA/metrics.json", "recA/summary.md", "recB/failure.json"], None),
    (["recA/overlay.png", "recA/sysA/metrics.json", "recA/sysB/failure.json"], None),
    (["recA/metrics.json", "recB/notes/x.txt"], "(no comparison.md, and not every folder"),
    (["recA/metrics.json", "recB/"], "(no comparison.md, and not every folder"),
    (["comparison.md", "recA/", "notes.txt"], "(it holds notes.txt)"),
    (["metrics.json", "summary.md", "bag/"], "(it holds metrics.json, summary.md)"),  # a single run's folder
])
def test_comparison_folder_rule(tmp_path, names, fragment):
    folder = tmp_path / "cmp" if names is None else _make(tmp_path / "cmp", names)
    if fragment is None:
        check_comparison_folder(folder)
    else:
        with pytest.raises(OutputError, match="refusing to write into .*: it is not a tartanvo-replay comparison folder") as info:
            check_comparison_folder(folder)
        assert fragment in str(info.value)


def test_an_unreadable_folder_is_an_output_error_not_a_traceback(tmp_path, monkeypatch):
    """A folder the user may not list (e.g. left by another user; simulated: the tests run as root here)."""
    out = _make(tmp_path / "cmp", ["recA/metrics.json", "recB/"])
    listing = Path.iterdir

    def iterdir(self: Path):
        if self.name == "recB":
            raise PermissionError(13, "Permission denied", str(self))
        return listing(self)

    monkeypatch.setattr(Path, "iterdir", iterdir)
    with pytest.raises(OutputError, match="cannot check .* before writing into it: .*Permission denied"):
        check_comparison_folder(out)
    with pytest.raises(OutputError, match="cannot check .* before replacing it: .*Permission denied"):
        check_replaceable(out / "recB")


def test_batch_refuses_a_foreign_out_folder_before_any_work(recordings, tmp_path, capsys):
    """No model load (the checkpoint does not exist), nothing written."""
    out = _make(tmp_path / "D", ["comparison.md", "notes.txt"])
    line = _error_line(main(["batch", str(recordings["euroc_folder"]), "--out", str(out), "--checkpoint",
                             str(tmp_path / "none.pt"), "--quiet"]), OutputError.EXIT_CODE, capsys)
    assert f"refusing to write into {out}: it is not a tartanvo-replay comparison folder (it holds notes.txt)" in line
    assert sorted(p.name for p in out.iterdir()) == ["comparison.md", "notes.txt"]


@pytest.mark.parametrize("layout", ["out_with_a_file", "recording_with_a_file", "out_is_a_file"])
def test_score_refuses_folders_holding_other_files(recordings, tmp_path, capsys, layout):
    csv = recordings["euroc_folder"] / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    out = tmp_path / "D"
    if layout == "out_is_a_file":
        out.write_text("mine")
    elif layout == "out_with_a_file":
        _make(out, ["notes.txt"])
    else:
        _make(out, ["comparison.md", "rec/", "rec/notes.txt"])
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    line = _error_line(main(["score", str(csv), "--gt", str(csv), "--recording", "rec", "--out", str(out)]),
                       OutputError.EXIT_CODE, capsys)
    target = out / "rec" if layout == "recording_with_a_file" else out
    assert f"refusing to write into {target}: it is not a tartanvo-replay" in line
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == before


def test_score_with_a_missing_ground_truth_bag_is_one_line(tmp_path, capsys):
    est = tmp_path / "est.tum"
    est.write_text("0 0 0 0 0 0 0 1\n")
    line = _error_line(main(["score", str(est), "--gt", str(tmp_path / "missing.mcap"), "--out", str(tmp_path / "o")]),
                       GroundTruthError.EXIT_CODE, capsys)
    assert line.endswith(f"ground truth not found: {tmp_path / 'missing.mcap'}")
    assert not (tmp_path / "o").exists()


def test_an_unwritable_comparison_is_an_output_error(recordings, tmp_path, capsys, monkeypatch):
    def full(path: object, text: str) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(compare, "atomic_write_text", full)
    csv = recordings["euroc_folder"] / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    out = tmp_path / "o"
    line = _error_line(main(["score", str(csv), "--gt", str(csv), "--out", str(out), "--min-poses", "3"]),
                       OutputError.EXIT_CODE, capsys)
    assert f"cannot write {out / 'comparison.md'}: [Errno 28] No space left on device" in line


def test_batch_checks_a_shared_ground_truth_once_and_keeps_previous_results(recordings, tmp_path, capsys):
    """``--gt missing.tum`` is one mistake, not each recording's failure: one error line, previous results intact."""
    out = tmp_path / "batch"
    write_comparison(out, {"euroc": {"oracle": _oracle_run(recordings["euroc_folder"], out / "euroc")}})
    before = (out / "euroc" / "metrics.json").read_bytes()
    missing = tmp_path / "missing.tum"
    line = _error_line(main(["batch", str(recordings["euroc_folder"]), str(recordings["mcap"]), "--out", str(out),
                             "--gt", str(missing), "--checkpoint", str(tmp_path / "none.pt"), "--quiet"]),
                       GroundTruthError.EXIT_CODE, capsys)
    assert line.endswith(f"--gt {missing} not found")
    assert sorted(p.name for p in out.iterdir()) == ["comparison.md", "euroc"]
    assert (out / "euroc" / "metrics.json").read_bytes() == before
    assert not (out / "euroc" / "failure.json").exists()


def _shift_ground_truth(folder: Path, shift_ns: int) -> None:
    """Shift every stamp of a EuRoC folder's ground-truth csv by ``shift_ns``: no overlap with its images."""
    csv = folder / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    lines = csv.read_text().splitlines()
    shifted = [line if line.startswith("#") else f"{int(line.split(',')[0]) + shift_ns},{line.split(',', 1)[1]}"
               for line in lines]
    csv.write_text("\n".join(shifted) + "\n")


def test_batch_keeps_a_previous_success_of_a_recording_that_now_fails(recordings, random_checkpoint, tmp_path, capsys):
    """A recording whose images became unreadable (no frames) and one whose ground truth no longer overlaps keep their
    previous results folder as it was (stderr says so, the table shows the failure); a new failing one gets
    failure.json."""
    a, b = tmp_path / "a", tmp_path / "b"
    for folder in (a, b):
        shutil.copytree(recordings["euroc_folder"], folder)
    out = tmp_path / "batch"
    args = ["--out", str(out), "--checkpoint", str(random_checkpoint), "--max-frames", "4", "--min-poses", "3",
            "--threads", "1", "--quiet", "--name", "rand"]
    assert main(["batch", str(a), str(b), *args]) == 0
    before = {rec: (out / rec / "metrics.json").read_bytes() for rec in ("a", "b")}
    capsys.readouterr()
    for png in (a / "mav0" / "cam0" / "data").iterdir():
        png.write_bytes(b"not a png")
    _shift_ground_truth(b, 1000 * 10**9)
    assert main(["batch", str(a), str(b), str(tmp_path / "c"), *args]) == RecordingError.EXIT_CODE  # all failed: the last
    err = capsys.readouterr().err
    for rec in ("a", "b"):
        assert f"{rec}: the previous results in {out / rec} are kept" in err, err
        assert (out / rec / "metrics.json").read_bytes() == before[rec]
        assert not (out / rec / "failure.json").exists()
    assert "input not found" in json.loads((out / "c" / "failure.json").read_text())["reason"]
    row = next(line for line in (out / "comparison.md").read_text().splitlines() if line.startswith("| rand |"))
    cells = [c.strip() for c in row.strip("|").split("|")][1:]
    assert cells[0].startswith("x (") and "no usable image frame" in cells[0], cells
    assert cells[1].startswith("x (no time overlap"), cells
    assert cells[2].startswith("x (input not found"), cells


def test_no_time_overlap_keeps_the_estimate(recordings, tmp_path):
    """As for a degenerate trajectory: the estimate and failure.json are written, the error names the folder."""
    folder = tmp_path / "shifted"
    shutil.copytree(recordings["euroc_folder"], folder)
    _shift_ground_truth(folder, 1000 * 10**9)
    out = tmp_path / "o"
    with pytest.raises(NoOverlapError, match="no time overlap") as info:
        _oracle_run(folder, out)
    assert type(info.value) is NoOverlapError and info.value.kept_output == out
    assert f"the estimate is kept in {out}" in str(info.value)
    assert {p.name for p in out.iterdir()} == {"estimate_tum.txt", "failure.json", "summary.md", "bag"}
    assert len(read_tum(out / "estimate_tum.txt")) == 12
    assert json.loads((out / "failure.json").read_text())["reason"].startswith("no time overlap")


def test_score_names_a_euroc_recording_after_its_sequence(recordings, tmp_path):
    """``--gt SEQ/mav0`` and ``--gt SEQ/mav0/state_groundtruth_estimate0/data.csv`` both name the recording SEQ
    (as batch mode names its folders), so two systems scored that way land in one recording."""
    mav0 = recordings["euroc_folder"] / "mav0"
    csv = mav0 / "state_groundtruth_estimate0" / "data.csv"
    out = tmp_path / "o"
    for name, gt in (("a", mav0), ("b", csv)):
        assert main(["score", str(csv), "--names", name, "--gt", str(gt), "--out", str(out), "--min-poses", "3"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["comparison.md", "euroc"]
    assert sorted(p.name for p in (out / "euroc").iterdir()) == ["a", "b", "overlay.png"]
    assert _unique_names([mav0, recordings["euroc_folder"], csv]) == ["euroc", "euroc_2", "euroc_3"]


def _copy_with_last_image_stamped(source: Path, target: Path, stamp_ns: int) -> None:
    """Copy a ROS 2 bag; the header stamp of its last image becomes ``stamp_ns`` (log times kept)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    time_type = store.types["builtin_interfaces/msg/Time"]
    with AnyReader([source], default_typestore=store) as reader:
        images = sum(c.msgcount for c in reader.connections if c.topic == "/cam0/image_raw")
        with Writer(target, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            out = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections}
            seen = 0
            for connection, stamp, raw in reader.messages():
                if connection.topic == "/cam0/image_raw":
                    seen += 1
                    if seen == images:
                        msg = reader.deserialize(raw, connection.msgtype)
                        msg.header.stamp = time_type(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
                        raw = store.serialize_cdr(msg, connection.msgtype)
                writer.write(out[connection.id], stamp, raw)


def test_coverage_span_of_a_replay_includes_a_frame_stamped_backwards(recordings, random_checkpoint, tmp_path):
    """The last image stamped before the first is rejected by the pipeline; the replay's coverage span is the images'
    first to last stamp (min, max), as score mode's, not bag order's first and last (a reversed span: coverage 0)."""
    images = small_euroc_spec().stamps_ns()
    bag = tmp_path / "backwards"
    _copy_with_last_image_stamped(recordings["mcap"], bag, images[0] - 50_000_000)
    assert main([str(bag), "--out", str(tmp_path / "run"), "--checkpoint", str(random_checkpoint), "--gt-offset", *OFFSET,
                 "--threads", "1", "--quiet"]) == 0
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["frames_rejected"] == 1 and metrics["frames_associated"] == 11
    assert main(["score", str(tmp_path / "run" / "estimate_tum.txt"), "--names", "est", "--gt", str(bag), "--gt-offset",
                 *OFFSET, "--recording", "rec", "--out", str(tmp_path / "s"), "--min-poses", "3"]) == 0
    scored = json.loads((tmp_path / "s" / "rec" / "est" / "metrics.json").read_text())
    assert 0.5 < metrics["coverage"] < 1.0
    assert metrics["coverage"] == pytest.approx(scored["coverage"], abs=1e-12)


def test_an_interrupted_replacement_restores_the_previous_results(tmp_path, monkeypatch):
    """Ctrl-C between moving the old folder aside and renaming the new one in: the old one is back, nothing left."""
    out = tmp_path / "out"
    with staged_dir(out) as stage:
        (stage / "metrics.json").write_text("{}")
    real_replace = os.replace

    def interrupted(src: Path, dst: Path) -> None:
        if Path(src).name.startswith(".out.tmp-"):
            raise KeyboardInterrupt
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        with staged_dir(out) as stage:
            (stage / "metrics.json").write_text('{"new": 1}')
    monkeypatch.undo()
    assert (out / "metrics.json").read_text() == "{}"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_help_names_the_batch_and_score_modes():
    text = replay_parser().format_help()
    assert "tartanvo-replay batch INPUT [INPUT ...] --out DIR" in text
    assert "tartanvo-replay score EST [EST ...] --gt GT --out DIR" in text and "tartanvo-replay score --help" in text
