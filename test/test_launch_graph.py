"""The launch file's graph choice (person: fusion -> rpsm; people: people_2d -> people) and the people graph's
2D stage split over processes, checked everywhere: the launch file imports ROS 2 `launch` only inside its
functions, so its pure parts run without it."""

import ast
import importlib.util
from pathlib import Path

import pytest
import yaml

from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.graph_choice import DEFAULT_CAMERAS, GRAPH_CHOICES, people_2d_plan, resolve_graph, split_cameras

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
    assert {"params_file", "graph", "people_2d_processes", "bag", "rate", "eval", "output_dir"} == set(declared)
    default = next(k.value.value for k in declared["graph"].keywords if k.arg == "default_value")
    assert default == "auto" and ("auto", *launch_module.GRAPH_STAGES) == GRAPH_CHOICES
    setup = (REPO / "setup.py").read_text()
    for name in {n for names in launch_module.GRAPH_STAGES.values() for n in names} | {"sync_node"}:
        assert f"{name} = mvpose_ros.ros.nodes.{name}:main" in setup


def test_people_2d_processes_deal_the_cameras_over_named_nodes(launch_module, tmp_path):
    keypoints, graph = str(REPO / "config" / "graph_keypoints.yaml"), str(REPO / "config" / "graph.yaml")
    plan = launch_module.stage_processes
    assert plan("auto", keypoints) == [("people_2d_node", "people_2d_node", {}), ("people_node", "people_node", {})]
    two = plan("auto", keypoints, "2")
    section = yaml.safe_load(Path(keypoints).read_text())["people_2d_node"]["ros__parameters"]
    assert [(e, n) for e, n, _ in two] == [("people_2d_node", "people_2d_node_0"),
                                          ("people_2d_node", "people_2d_node_1"), ("people_node", "people_node")]
    # a renamed node does not read the people_2d_node section: it is passed whole, with the node's cameras
    assert two[0][2] == section | {"cameras": ["cam_0", "cam_2"]}
    assert two[1][2] == section | {"cameras": ["cam_1", "cam_3"]}
    assert [e for e, _, _ in plan("person", graph, "3")] == ["fusion_node", "rpsm_node"]  # no 2D people there
    four = [extra["cameras"] for _, _, extra in plan("people", graph, " 4 ")[:-1]]
    assert four == [["cam_0"], ["cam_1"], ["cam_2"], ["cam_3"]]  # graph.yaml's people_2d_node cameras
    with pytest.raises(MvposeError, match="people_2d_processes must be an integer from 1 to the 4 cameras, got 5"):
        plan("people", keypoints, "5")
    with pytest.raises(MvposeError, match="people_2d_processes must be an integer, got 'two'"):
        people_2d_plan(keypoints, "two")
    # the cameras come from people_2d_node's section, else people_node's or sync_node's, else the default
    six = tmp_path / "six.yaml"
    six.write_text(yaml.safe_dump({"people_node": {"ros__parameters": {"cameras": [f"c{i}" for i in range(6)]}}}))
    assert [extra["cameras"] for _, extra in people_2d_plan(six, 3)] == [["c0", "c3"], ["c1", "c4"], ["c2", "c5"]]
    assert split_cameras(list(DEFAULT_CAMERAS), 1) == [list(DEFAULT_CAMERAS)]
    with pytest.raises(MvposeError, match="from 1 to the 4 cameras, got 0"):
        split_cameras(list(DEFAULT_CAMERAS), 0)
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"people_2d_node": {"ros__parameters": {"cameras": "cam_0"}}}))
    with pytest.raises(MvposeError, match="people_2d_node 'cameras' must be a list of camera names"):
        people_2d_plan(bad, 2)


def test_the_default_cameras_are_the_nodes_default():
    from mvpose_ros.ros.graph_params import CAMERAS_PARAM

    assert list(DEFAULT_CAMERAS) == CAMERAS_PARAM.default
