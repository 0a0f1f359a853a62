"""``tartanvo-synth``: write synthetic recordings (EuRoC folder, ROS 2 / ROS 1 bags, training shards),
benchmark the renderer and draw preview montages."""
from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from rosbags.rosbag1 import WriterError as Ros1WriterError
from rosbags.rosbag2 import WriterError as Ros2WriterError

from msg_adapters import CODECS

from ..geometry import xyz_quat_xyzw
from .bags import GROUND_TRUTH, PROFILES, euroc_spec, ground_truth_offset, realsense_spec, write_rosbag1, write_rosbag2
from .camera import CameraSpec, pinhole
from .euroc import write_euroc
from .preview import benchmark, write_montages
from .scene import SCENE_KINDS
from .sequence import SequenceSpec
from .trajectory import MAV_LEVELS, TRAJECTORY_KINDS
from .training import write_training_shards


DEFAULT_SEED = 200
"""Default scene seed of generated recordings: outside the bundled model's training and validation scenes."""


def _add_sequence_args(p: argparse.ArgumentParser, frames: int) -> None:
    p.add_argument("--frames", type=int, default=frames, help="number of images (default %(default)s)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED,
                   help="scene/trajectory/noise seed (default %(default)s: a scene the bundled model was not trained on; "
                        "it was trained on seeds 0-9 and validated on 100-101, the held-out evaluation uses 300-303)")
    p.add_argument("--scene", choices=SCENE_KINDS, help="scene kind (default: the profile's)")
    p.add_argument("--trajectory", choices=TRAJECTORY_KINDS, help="trajectory kind (default: the profile's)")
    p.add_argument("--level", choices=tuple(MAV_LEVELS), default="medium", help="MAV difficulty (default %(default)s)")
    p.add_argument("--scale", type=float, default=1.0, help="image scale factor (default %(default)s: full size)")
    p.add_argument("--blur", type=int, default=1, help="motion-blur samples per frame (default %(default)s: none)")


def _add_compressed_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--compressed", choices=CODECS,
                   help="write the images as sensor_msgs/CompressedImage of this codec on <image topic>/compressed "
                        "(default: raw sensor_msgs/Image)")


def _image_kind(compressed: str | None) -> str:
    """``"raw images"`` or ``"png-compressed images"`` for the summary line."""
    return "raw images" if compressed is None else f"{compressed}-compressed images"


def _spec(args: argparse.Namespace, profile: str) -> SequenceSpec:
    make = euroc_spec if profile == "euroc" else realsense_spec
    base = make()
    overrides = {"n_frames": args.frames, "seed": args.seed, "level": args.level, "blur_samples": args.blur}
    if args.scene:
        overrides["scene_kind"] = args.scene
    if args.trajectory:
        overrides["trajectory_kind"] = args.trajectory
    if args.scale != 1.0:
        overrides["camera"] = base.camera.scaled(args.scale)
    return make(**overrides)


def _cmd_sample(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    mav0 = write_euroc(args.out, euroc_spec(n_frames=args.frames, seed=args.seed))
    print(f"wrote EuRoC-format sample {mav0} ({args.frames} frames of 752x480 at 20 Hz, ground truth 200 Hz) "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_euroc(args: argparse.Namespace) -> int:
    mav0 = write_euroc(args.out, _spec(args, "euroc"))
    print(f"wrote {mav0}")
    return 0


def _cmd_rosbag2(args: argparse.Namespace) -> int:
    path = write_rosbag2(args.out, _spec(args, args.profile), args.profile, args.storage, args.gt, args.compressed)
    print(f"wrote ROS 2 bag {path} ({args.profile}, {args.storage}, {_image_kind(args.compressed)})")
    _print_replay_hint(path, args.profile, args.gt)
    return 0


def _cmd_rosbag1(args: argparse.Namespace) -> int:
    path = write_rosbag1(args.out, _spec(args, "euroc"), args.gt, args.compressed)
    print(f"wrote ROS 1 bag {path} ({_image_kind(args.compressed)})")
    _print_replay_hint(path, "euroc", args.gt)
    return 0


def _print_replay_hint(path: Path, profile: str, ground_truth: str) -> None:
    """The command that replays and scores the bag: with the camera's pose in the ground truth's frame (``--gt-offset``),
    except for position-only ground truth."""
    command = f"tartanvo-replay {shlex.quote(str(path))} --out RESULTS"
    offset = ground_truth_offset(profile, ground_truth)
    if offset is None:
        print(f"replay: {command} (position-only ground truth: translation metrics only)")
        return
    print(f"replay: {command} --gt-offset " + " ".join(f"{v:.9g}" for v in xyz_quat_xyzw(offset)))


def _cmd_training(args: argparse.Namespace) -> int:
    cam = CameraSpec(args.width, args.height, args.focal, args.focal, args.width / 2.0, args.height / 2.0)
    paths = write_training_shards(args.out, args.seed, args.n, args.shard_size, camera=cam, color=args.color)
    print(f"wrote {args.n} pairs in {len(paths)} shards under {args.out}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    cams = [None] if not args.pinhole else [None, pinhole(752, 480, 90.0)]
    for cam in cams:
        for r in benchmark(args.frames, cam):
            print(f"{r.scene:9s} {r.camera:9s} {r.width}x{r.height}: render {r.render_fps:5.1f} fps, "
                  f"with sensor effects {r.full_fps:5.1f} fps; CPU {r.cpu_ms_per_frame:5.1f} ms/frame")
    return 0


def _cmd_montage(args: argparse.Namespace) -> int:
    for p in write_montages(args.out, args.seed):
        print(f"wrote {p} ({p.stat().st_size // 1024} KiB)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Argument parser with the subcommands sample, euroc, rosbag2, rosbag1, training, bench, montage."""
    parser = argparse.ArgumentParser(prog="tartanvo-synth", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("sample", help="small EuRoC-format recording for the demo (a few seconds)")
    p.add_argument("--out", type=Path, required=True, help="output folder (gets mav0/)")
    p.add_argument("--frames", type=int, default=60, help="number of images (default %(default)s)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED,
                   help="scene/trajectory seed (default %(default)s: not a scene the bundled model was trained on)")
    p.set_defaults(func=_cmd_sample)
    p = sub.add_parser("euroc", help="EuRoC ASL folder (mav0/cam0, state_groundtruth_estimate0)")
    p.add_argument("--out", type=Path, required=True)
    _add_sequence_args(p, 400)
    p.set_defaults(func=_cmd_euroc)
    p = sub.add_parser("rosbag2", help="ROS 2 bag, EuRoC or RealSense topics")
    p.add_argument("--out", type=Path, required=True, help="bag directory (must not exist)")
    p.add_argument("--profile", choices=PROFILES, default="euroc")
    p.add_argument("--storage", choices=("sqlite3", "mcap"), default="mcap")
    p.add_argument("--gt", choices=GROUND_TRUTH, default="vicon", help="EuRoC ground-truth topic")
    _add_compressed_arg(p)
    _add_sequence_args(p, 400)
    p.set_defaults(func=_cmd_rosbag2)
    p = sub.add_parser("rosbag1", help="ROS 1 .bag with EuRoC topics")
    p.add_argument("--out", type=Path, required=True, help=".bag file (must not exist)")
    p.add_argument("--gt", choices=GROUND_TRUTH, default="vicon")
    _add_compressed_arg(p)
    _add_sequence_args(p, 400)
    p.set_defaults(func=_cmd_rosbag1)
    p = sub.add_parser("training", help=".npz shards of frame pairs with exact flow and motion")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--n", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shard-size", type=int, default=64)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=448)
    p.add_argument("--focal", type=float, default=320.0)
    p.add_argument("--color", action="store_true", help="BGR images instead of mono8")
    p.set_defaults(func=_cmd_training)
    p = sub.add_parser("bench", help="renderer frames per second at 752x480")
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--pinhole", action="store_true", help="also time an undistorted 752x480 camera")
    p.set_defaults(func=_cmd_bench)
    p = sub.add_parser("montage", help="PNG montages of the scenes and a flow picture")
    p.add_argument("--out", type=Path, default=Path("docs/img"))
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_cmd_montage)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``tartanvo-synth``."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (OSError, Ros1WriterError, Ros2WriterError) as exc:  # an output that exists or cannot be written: one line, no traceback
        sys.stderr.write(f"tartanvo-synth: error: {exc}\n")
        return 1


if __name__ == "__main__":
    sys.exit(main())
