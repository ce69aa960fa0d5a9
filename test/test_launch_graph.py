"""The launch file's graph choice (person: fusion -> rpsm; people: people_2d -> people), checked everywhere:
the launch file imports ROS 2 `launch` only inside its functions, so its pure parts run without it."""

import ast
import importlib.util
from pathlib import Path

import pytest

from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.graph_choice import GRAPH_CHOICES, resolve_graph

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / "launch" / "mvpose.launch.py"


@pytest.fixture(scope="module")
def launch_module():
    spec = importlib.util.spec_from_file_location("mvpose_launch_pure", LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_graph_argument_picks_the_stage_nodes(launch_module):
    stages = launch_module.graph_stages
    graph, keypoints = str(REPO / "config" / "graph.yaml"), str(REPO / "config" / "graph_keypoints.yaml")
    assert stages("auto", graph) == ("fusion_node", "rpsm_node")  # every section: the one-person graph
    assert stages("auto", keypoints) == ("people_2d_node", "people_node")
    assert stages("auto", str(REPO / "config" / "graph_real_multi.yaml")) == ("people_2d_node", "people_node")
    assert stages("people", graph) == ("people_2d_node", "people_node")
    assert stages(" Person ", keypoints) == ("fusion_node", "rpsm_node")
    with pytest.raises(MvposeError, match="launch argument 'graph' must be one of"):
        stages("both", graph)
    assert resolve_graph("auto", None) == "person"


def test_launch_declares_the_graph_argument_and_every_stage_is_an_executable(launch_module):
    tree = ast.parse(LAUNCH.read_text(), str(LAUNCH))
    declared = {call.args[0].value: call for call in ast.walk(tree) if isinstance(call, ast.Call)
                and getattr(call.func, "id", "") == "DeclareLaunchArgument"}
    assert {"params_file", "graph", "bag", "rate", "eval", "output_dir"} == set(declared)
    default = next(k.value.value for k in declared["graph"].keywords if k.arg == "default_value")
    assert default == "auto" and ("auto", *launch_module.GRAPH_STAGES) == GRAPH_CHOICES
    setup = (REPO / "setup.py").read_text()
    for name in {n for names in launch_module.GRAPH_STAGES.values() for n in names} | {"sync_node"}:
        assert f"{name} = mvpose_ros.ros.nodes.{name}:main" in setup
