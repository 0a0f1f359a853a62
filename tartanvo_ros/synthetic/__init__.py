"""Synthetic recordings with exact ground truth: box-scene ray casting, exact flow, trajectories, writers.

Main entry points: ``build_scene``, ``Renderer``, ``exact_flow``, ``make_trajectory`` and the camera
presets ``euroc_cam0`` / ``realsense_infra1`` / ``pinhole``. See the README section "Synthetic recordings".
"""
from .camera import CameraSpec, euroc_cam0, pinhole, realsense_infra1
from .flow import exact_flow
from .render import Photometric, Renderer, RenderResult
from .scene import SCENE_KINDS, Scene, build_scene
from .trajectory import TRAJECTORY_KINDS, Trajectory, make_trajectory

__all__ = [
    "SCENE_KINDS",
    "TRAJECTORY_KINDS",
    "CameraSpec",
    "Photometric",
    "RenderResult",
    "Renderer",
    "Scene",
    "Trajectory",
    "build_scene",
    "euroc_cam0",
    "exact_flow",
    "make_trajectory",
    "pinhole",
    "realsense_infra1",
]
