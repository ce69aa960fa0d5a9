"""The launch file: compiles everywhere; builds its description where ROS 2 launch is installed."""

import ast
import importlib.util
from pathlib import Path

import pytest

LAUNCH = Path(__file__).resolve().parents[1] / "launch" / "mvpose.launch.py"


def test_launch_file_compiles_and_starts_every_node():
    source = LAUNCH.read_text()
    tree = ast.parse(source, str(LAUNCH))
    compile(tree, str(LAUNCH), "exec")
    names = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert {"sync_node", "fusion_node", "rpsm_node", "replay_node", "eval_node"} <= names
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    setup = (LAUNCH.parents[1] / "setup.py").read_text()
    for name in ("sync_node", "fusion_node", "rpsm_node", "replay_node", "eval_node"):
        assert f"{name} = mvpose_ros.ros.nodes.{name}:main" in setup


def test_launch_description_builds_where_launch_is_installed():
    pytest.importorskip("launch", reason="ROS 2 'launch' is not installed (not on PyPI)")
    pytest.importorskip("launch_ros", reason="ROS 2 'launch_ros' is not installed")
    spec = importlib.util.spec_from_file_location("mvpose_launch", LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    assert len(description.entities) == 11
