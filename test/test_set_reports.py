"""Set reports (`sync/sets`, `heatmaps/sets`) parse to (stamp, cameras) or fail with the topic named."""

import pytest

pytest.importorskip("rclpy", reason="ROS 2 Python packages are not installed")

from mvpose_ros.errors import MvposeError  # noqa: E402
from mvpose_ros.ros.stamp_sets import parse_set_report  # noqa: E402


def test_parses_a_report():
    assert parse_set_report('{"stamp_ns": 1500000000, "cameras": ["cam_0", "cam_2"]}', "/sync/sets") == (
        1500000000, ["cam_0", "cam_2"])


@pytest.mark.parametrize("data", ["{not json", "[]", '{"stamp_ns": "x", "cameras": []}', '{"cameras": ["a"]}',
                                  '{"stamp_ns": 1, "cameras": 5}', "null"])
def test_malformed_reports_name_the_topic(data):
    with pytest.raises(MvposeError, match="/sync/sets: malformed set report"):
        parse_set_report(data, "/sync/sets")
