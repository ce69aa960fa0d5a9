"""The graph's parameter file and node parameter specs agree; bad values name the node and parameter."""

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from test_sync_node import REPO  # noqa: E402

from mvpose_ros.core.pose3d.pictorial import RpsmConfig  # noqa: E402
from mvpose_ros.errors import MvposeError  # noqa: E402
from mvpose_ros.ros.graph import node_overrides  # noqa: E402
from mvpose_ros.ros.graph_params import EVAL_PARAMS, FUSION_PARAMS, REPLAY_PARAMS, RPSM_PARAMS, rpsm_config  # noqa: E402
from mvpose_ros.ros.params import load_params_file, validate_all  # noqa: E402

GRAPH = REPO / "config" / "graph.yaml"


@pytest.mark.parametrize("node,specs", [("fusion_node", FUSION_PARAMS), ("rpsm_node", RPSM_PARAMS),
                                        ("replay_node", REPLAY_PARAMS), ("eval_node", EVAL_PARAMS)])
def test_graph_yaml_sections_are_complete_and_match_the_defaults(node, specs):
    values = load_params_file(GRAPH, node)
    assert set(values) == {s.name for s in specs}
    checked = validate_all(specs, values, node)
    assert checked == {s.name: s.default for s in specs}  # the file documents the defaults
    assert all(s.description for s in specs)


def test_rpsm_parameters_build_the_config_and_bad_values_are_named():
    values = validate_all(RPSM_PARAMS, load_params_file(GRAPH, "rpsm_node"), "rpsm_node")
    config = rpsm_config(values)
    assert config == RpsmConfig(batch_size=1, torch_threads=1)
    with pytest.raises(MvposeError, match="rpsm_node: parameter 'method'"):
        node_overrides(GRAPH, "rpsm_node", {"method": "magic"})
    with pytest.raises(MvposeError, match="rpsm_node: parameter 'bins': 1 is below the minimum 2"):
        node_overrides(GRAPH, "rpsm_node", {"bins": 1})
    with pytest.raises(MvposeError, match=r"fusion_node: unknown parameter\(s\) \['colour'\]"):
        node_overrides(GRAPH, "fusion_node", {"colour": "red"})
    params = {p.name: p.value for p in node_overrides(GRAPH, "replay_node", {"rate": 0})}
    assert params["rate"] == 0.0 and isinstance(params["rate"], float)
