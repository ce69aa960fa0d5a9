"""Pose output messages: PoseArray with NaN joints, MarkerArray layout, confidence with its stamp."""

import math

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from mvpose_ros.core.skeleton import H36M17  # noqa: E402
from mvpose_ros.io.synthetic import load_motion  # noqa: E402
from mvpose_ros.ros.markers import (  # noqa: E402
    confidence_message,
    confidence_stamp_ns,
    pose_array,
    pose_array_to_numpy,
    pose_markers,
)
from mvpose_ros.ros.sync import ns_to_stamp  # noqa: E402


def test_pose_array_keeps_order_and_nan_joints():
    joints = load_motion().joints[42].copy()
    joints[5] = np.nan
    msg = deserialize_message(serialize_message(pose_array(joints, ns_to_stamp(7 * 10**9 + 5))), type(pose_array(
        joints, ns_to_stamp(0))))
    assert msg.header.frame_id == "world" and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (7, 5)
    back = pose_array_to_numpy(msg)
    assert back.shape == (17, 3) and np.all(np.isnan(back[5]))
    np.testing.assert_array_equal(np.delete(back, 5, 0), np.delete(joints, 5, 0))
    assert all((p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w) == (0, 0, 0, 1) for p in msg.poses)


def test_markers_delete_all_then_joints_and_bones_without_nan():
    joints = load_motion().joints[0].copy()
    joints[H36M17.index("l_wrist")] = np.nan
    confidence = np.linspace(0, 1, 17)
    stamp = ns_to_stamp(3 * 10**9)
    markers = pose_markers(joints, confidence, stamp).markers
    assert [m.action for m in markers] == [Marker.DELETEALL, Marker.ADD, Marker.ADD]
    assert [m.type for m in markers[1:]] == [Marker.SPHERE_LIST, Marker.LINE_LIST]
    assert all(m.header.frame_id == "world" and m.header.stamp.sec == 3 for m in markers)
    spheres, lines = markers[1], markers[2]
    assert len(spheres.points) == 16 and len(spheres.colors) == 16
    assert len(lines.points) == 2 * (len(H36M17.edges) - 1)  # the elbow-wrist bone is left out
    points = np.array([[p.x, p.y, p.z] for p in lines.points])
    assert np.all(np.isfinite(points))
    np.testing.assert_allclose(points[0], joints[H36M17.edges[0][0]])
    assert spheres.colors[0].g == 0.0 and spheres.colors[-1].g == 1.0
    MarkerArray(markers=markers)  # a valid message


def test_confidence_carries_its_stamp():
    msg = confidence_message(np.array([0.5, np.nan, 1.0]), 12_345_678_901)
    assert list(msg.data) == [0.5, 0.0, 1.0]
    assert confidence_stamp_ns(msg) == 12_345_678_901
    assert msg.layout.dim[0].label == "joints" and msg.layout.dim[0].size == 3
    msg.layout.dim = []
    assert confidence_stamp_ns(msg) is None
    assert math.isclose(msg.data[2], 1.0)
