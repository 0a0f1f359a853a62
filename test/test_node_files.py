"""The shipped parameter files hold only known parameters with valid values; the launch file compiles."""
from __future__ import annotations

import py_compile
from pathlib import Path

import pytest
import yaml

from tartanvo_ros.node_params import PARAMS, SPECS, check_value, config_from_values

REPO = Path(__file__).resolve().parent.parent
CONFIGS = [REPO / "config" / name for name in ("tartanvo.yaml", "euroc.yaml", "realsense_d435i.yaml")]


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_config_file_is_valid(path):
    data = yaml.safe_load(path.read_text())
    values = data["/**"]["ros__parameters"]
    for name, value in values.items():
        assert name in SPECS, f"{path.name}: unknown parameter {name}"
        assert type(value) is type(SPECS[name].default), f"{path.name}: {name} has ROS type {type(value).__name__}"
        assert check_value(SPECS[name], value) is None
    config_from_values(values)


def test_default_config_lists_every_parameter_with_its_default():
    values = yaml.safe_load((REPO / "config" / "tartanvo.yaml").read_text())["/**"]["ros__parameters"]
    assert set(values) == {p.name for p in PARAMS}
    for p in PARAMS:
        assert values[p.name] == pytest.approx(p.default) if isinstance(p.default, (float, list)) else values[p.name] == p.default


def test_launch_file_compiles(tmp_path):
    py_compile.compile(str(REPO / "launch" / "tartanvo.launch.py"), cfile=str(tmp_path / "launch.pyc"), doraise=True)


def test_readme_section_documents_every_parameter():
    text = (REPO / "README.md").read_text()
    missing = [p.name for p in PARAMS if f"| `{p.name}` |" not in text]
    assert not missing, f"parameters missing from the README table: {missing}"
