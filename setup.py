"""ament_python / pip build script for tartanvo_ros (both Python packages in one distribution)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "tartanvo_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["tartanvo_ros", "tartanvo_ros.*", "msg_adapters", "msg_adapters.*"]),
    package_data={PACKAGE: ["models/*.pt", "models/*.json"], "msg_adapters": ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    python_requires=">=3.10",
    # Honest ranges; the exact development/CI pins live in constraints.txt.
    # rclpy and the message packages come from a ROS 2 install (or the ros-jazzy-* wheels, see README).
    install_requires=[
        "numpy>=1.24",
        "opencv-python-headless>=4.8",
        "torch>=2.1",
        "rosbags>=0.10",
        "mcap>=1.1",
        "pyyaml>=6.0",
        "matplotlib>=3.7",
    ],
    extras_require={
        "ros": [
            "ros-jazzy-rclpy[fastrtps]>=7.1,<7.2",
            "ros-jazzy-common-interfaces>=5.3,<5.4",
        ],
        "test": ["pytest>=7", "hypothesis>=6", "mypy>=1.8", "evo>=1.28"],
        # ONNX Runtime for the pose network and PWC-Net's encoder (PipelineConfig.inference_backend; the exporter needs onnx).
        "onnx": ["onnxruntime>=1.17", "onnx>=1.15"],
    },
    zip_safe=False,
    maintainer="tartanvo_ros maintainers",
    maintainer_email="tartanvo-ros@example.com",
    description="TartanVO learning-based monocular visual odometry as a ROS 2 node",
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "tartanvo_node = tartanvo_ros.node:main",
            "tartanvo-replay = tartanvo_ros.replay.cli:main",
            "tartanvo-synth = tartanvo_ros.synthetic.cli:main",
            "tartanvo-train = tartanvo_ros.training.cli:main",
            "tartanvo-bench = tartanvo_ros.bench:main",
        ],
    },
)
