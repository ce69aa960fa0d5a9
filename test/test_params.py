"""Typed parameter specs: pure validation, the shipped graph.yaml, and declaration on a real rclpy node."""

import os
from pathlib import Path

import pytest

from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.params import ParamSpec, load_params_file, validate, validate_all

REPO = Path(__file__).resolve().parents[1]

SPECS = (
    ParamSpec("rate", "float", 30.0, "frames per second", minimum=0.1, maximum=240.0, read_only=False),
    ParamSpec("depth", "int", 5, "queue depth", minimum=1),
    ParamSpec("names", "str_list", ["a"], "names", min_items=1),
    ParamSpec("mode", "str", "fast", "mode", choices=("fast", "exact"), read_only=False),
    ParamSpec("on", "bool", True, "switch"),
)


def test_validate_normalizes_and_rejects_with_the_parameter_name():
    assert validate(SPECS[0], 30) == 30.0 and isinstance(validate(SPECS[0], 30), float)
    assert validate(SPECS[2], ("x", "y")) == ["x", "y"]
    for spec, bad, pattern in [
        (SPECS[0], 0.0, "'rate': 0.0 is below the minimum 0.1"),
        (SPECS[0], float("nan"), "'rate': must be finite"),
        (SPECS[1], 2.5, "'depth': expected int"),
        (SPECS[1], True, "'depth': expected int"),
        (SPECS[2], [], "'names': needs at least 1"),
        (SPECS[2], "abc", "'names': expected a list"),
        (SPECS[2], ["a", 3], r"'names'\[1\]: expected str"),
        (SPECS[3], "slow", "'mode': 'slow' is not one of"),
        (SPECS[4], 1, "'on': expected bool"),
    ]:
        with pytest.raises(MvposeError, match=pattern):
            validate(spec, bad, "my_node")
    with pytest.raises(MvposeError, match=r"my_node: unknown parameter\(s\) \['speed'\]"):
        validate_all(SPECS, {"speed": 1.0}, "my_node")
    with pytest.raises(MvposeError, match="unknown kind"):
        ParamSpec("x", "complex", 0, "no such kind")


def test_shipped_graph_yaml_is_valid_for_sync_node():
    pytest.importorskip("rclpy", reason="rclpy is not installed")
    from mvpose_ros.ros.sync import SYNC_PARAMS

    values = validate_all(SYNC_PARAMS, load_params_file(REPO / "config" / "graph.yaml", "sync_node"), "sync_node")
    assert values["cameras"] and 0 < values["slop"] < 0.1


def test_load_params_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("sync_node: [1, 2\n")
    with pytest.raises(MvposeError, match="bad.yaml: cannot read"):
        load_params_file(bad, "sync_node")
    bad.write_text("sync_node:\n  ros__parameters: 3\n")
    with pytest.raises(MvposeError, match="section 'sync_node'"):
        load_params_file(bad, "sync_node")
    good = tmp_path / "good.yaml"
    good.write_text("/other:\n  ros__parameters: {a: 1}\n")
    assert load_params_file(good, "other") == {"a": 1} and load_params_file(good, "sync_node") == {}


@pytest.fixture
def ros_context():
    rclpy = pytest.importorskip("rclpy", reason="rclpy is not installed")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=1 + os.getpid() % 101)
    yield context
    context.try_shutdown()


def test_declare_parameters_on_a_real_node(ros_context):
    import rclpy
    from rclpy.parameter import Parameter

    from mvpose_ros.ros.params import declare_parameters, reject_invalid_updates

    node = rclpy.create_node("param_probe", context=ros_context, start_parameter_services=False,
                             parameter_overrides=[Parameter("depth", value=7), Parameter("names", value=["p", "q"])])
    try:
        values = declare_parameters(node, SPECS)
        assert values == {"rate": 30.0, "depth": 7, "names": ["p", "q"], "mode": "fast", "on": True}
        descriptor = node.describe_parameter("rate")
        assert descriptor.description == "frames per second"
        assert descriptor.floating_point_range[0].to_value == 240.0
        changes = []
        reject_invalid_updates(node, SPECS, changes.append)
        assert node.set_parameters([Parameter("rate", value=60.0)])[0].successful
        assert changes == [{"rate": 60.0}] and node.get_parameter("rate").value == 60.0
        result = node.set_parameters([Parameter("mode", value="slow")])[0]
        assert not result.successful and "'mode'" in result.reason
        assert not node.set_parameters([Parameter("depth", value=9)])[0].successful  # read-only
    finally:
        node.destroy_node()


def test_declare_parameters_rejects_bad_override(ros_context):
    import rclpy
    from rclpy.parameter import Parameter

    from mvpose_ros.ros.params import declare_parameters

    node = rclpy.create_node("param_probe_bad", context=ros_context, start_parameter_services=False,
                             parameter_overrides=[Parameter("rate", value=1000.0)])
    try:
        with pytest.raises(MvposeError, match="param_probe_bad: parameter 'rate'"):
            declare_parameters(node, SPECS)
    finally:
        node.destroy_node()


def test_empty_list_default_declares_as_empty_list(ros_context):
    import rclpy

    from mvpose_ros.ros.params import ParamSpec, declare_parameters

    node = rclpy.create_node("param_probe_empty", context=ros_context, start_parameter_services=False)
    try:
        values = declare_parameters(node, [ParamSpec("topics", "str_list", [], "topics to play, all when empty")])
        assert values == {"topics": []}
    finally:
        node.destroy_node()
