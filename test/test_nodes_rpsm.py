"""rpsm_node as a real process over real DDS: heatmaps + camera infos in, poses, markers, confidence out.

This test publishes ground-truth heatmaps of the real shipped motion seen by the real H36M S9 rig, with
one corrupt (NaN) and one wrong-shaped heatmap, and one set without a report partner camera.
"""

import json

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from mvpose_ros.ros.qos import use_shm_profile  # noqa: E402

# this process's participants use the graph's transports too (set before any context exists): the
# builtin profile's UDP fragments of large messages get lost on a busy host and wait for a heartbeat
use_shm_profile()

from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from ros_harness import REPO, RosDomain, exit_of_bad_parameter, start_node, stop  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from std_msgs.msg import Float32MultiArray, String  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

CAMS = ["cam_0", "cam_1", "cam_2", "cam_3"]


def test_rpsm_node_estimates_poses_and_survives_bad_heatmaps(tmp_path):
    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth
    from mvpose_ros.io.synthetic import load_motion
    from mvpose_ros.ros.convert import camera_to_camera_info
    from mvpose_ros.ros.heatmap_msgs import heatmaps_to_image
    from mvpose_ros.ros.markers import confidence_stamp_ns, pose_array_to_numpy
    from mvpose_ros.ros.sync import ns_to_stamp, stamp_ns

    rig = load_shipped_rig("h36m_S9")
    grids = [heatmap_camera(c, 64, 48) for c in rig]
    motion = load_motion()
    frames = list(range(0, 80, 10))  # 8 sets
    ros = RosDomain("rpsm_node")
    node = ros.node
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = {"poses": {}, "markers": {}, "conf": {}, "std": {}, "status": []}
    node.create_subscription(PoseArray, "/human_pose_3d", lambda m: got["poses"].setdefault(stamp_ns(m), m), qos)
    node.create_subscription(MarkerArray, "/human_pose_3d/markers",
                             lambda m: got["markers"].setdefault(stamp_ns(m.markers[0]), m), qos)
    node.create_subscription(Float32MultiArray, "/human_pose_3d/confidence",
                             lambda m: got["conf"].setdefault(confidence_stamp_ns(m), np.array(m.data)), qos)
    node.create_subscription(Float32MultiArray, "/human_pose_3d/std",
                             lambda m: got["std"].setdefault(confidence_stamp_ns(m), np.array(m.data)), qos)
    node.create_subscription(String, "/human_pose_3d/status", lambda m: got["status"].append(json.loads(m.data)),
                             latched)
    pubs = {c: (node.create_publisher(Image, f"/{c}/heatmaps", qos),
                node.create_publisher(CameraInfo, f"/{c}/heatmaps/camera_info", qos)) for c in CAMS}
    params = ["--params-file", str(REPO / "config" / "graph.yaml"), "-p", "rig_file:=h36m_S9",
              "-p", "status_period:=0.1", "-p", "set_timeout:=0.3"]
    proc = start_node("rpsm_node", params, ros.env, tmp_path / "rpsm.log")

    def alive():
        assert proc.poll() is None, (tmp_path / "rpsm.log").read_text()

    try:
        # the node subscribes once its numba kernels are ready (it waits up to 120 s for them) plus start-up
        assert ros.spin_until(lambda: node.count_publishers("/human_pose_3d") and all(
            p.get_subscription_count() for pair in pubs.values() for p in pair), 240, alive=alive), \
            (tmp_path / "rpsm.log").read_text()
        for k, frame in enumerate(frames):
            stamp = ns_to_stamp(10**9 + k * 10**8)
            maps = render_ground_truth(motion.joints[frame], grids, 2.0)
            for v, cam in enumerate(CAMS):
                view = maps[v]
                if k == 2 and cam == "cam_1":
                    view = view.copy()
                    view[3, 10, 10] = np.nan
                if k == 4 and cam == "cam_2":
                    view = view[:16]  # 16 joints: wrong shape
                pubs[cam][0].publish(heatmaps_to_image(view, grids[v].frame_id, stamp))
                pubs[cam][1].publish(camera_to_camera_info(grids[v], stamp))
            ros.spin_for(0.15)
        ros.spin_until(lambda: got["status"] and got["status"][-1]["poses_out"] == len(frames)
                       and len(got["conf"]) == len(got["std"]) == len(frames), 60)
    finally:
        stop(proc)
        ros.close()
    text = (tmp_path / "rpsm.log").read_text()
    assert proc.returncode == 0, text
    stamps = [10**9 + k * 10**8 for k in range(len(frames))]
    assert sorted(got["poses"]) == stamps, (json.dumps(got["status"][-1]), text)
    for k, stamp in enumerate(stamps):
        msg = got["poses"][stamp]
        assert msg.header.frame_id == "world" and len(msg.poses) == 17
        assert all(p.orientation.w == 1.0 for p in msg.poses)
        error = np.linalg.norm(pose_array_to_numpy(msg) - motion.joints[frames[k]], axis=-1)
        assert error.mean() < 0.02, (k, error)  # 3 views (sets 2 and 4) still give a good pose
        markers = got["markers"][stamp].markers
        assert [m.action for m in markers][0] == Marker.DELETEALL
        assert [m.type for m in markers[1:]] == [Marker.SPHERE_LIST, Marker.LINE_LIST]
        assert len(markers[1].points) == 17 and len(markers[2].points) == 2 * 16
        assert got["conf"][stamp].shape == (17,) and np.all(got["conf"][stamp] > 0.5)
        std = got["std"][stamp]  # per-joint std, metres: finite and small for exact maps in 3-4 views
        assert std.shape == (17,) and np.all(np.isfinite(std)) and np.all((std > 0) & (std < 0.05)), std
    status = got["status"][-1]
    assert status["invalid"] == {"cam_0": 0, "cam_1": 1, "cam_2": 1, "cam_3": 0}
    assert status["sets_partial"] == 0 and status["sets_dropped"] == {} and status["dropped"] == {}
    assert "/cam_1/heatmaps: heatmap holds NaN" in text and "/cam_2/heatmaps: heatmap encoding '32FC16'" in text


@pytest.mark.parametrize("module,param,message", [
    ("rpsm_node", "method:=magic", "rpsm_node: error: rpsm_node: parameter 'method': 'magic' is not one of"),
    ("fusion_node", "source:=network", "fusion_node: error: fusion_node: parameter 'checkpoint' is needed"),
    ("eval_node", "status_period:=0.0", "eval_node: error: eval_node: parameter 'status_period' (float)"),
])
def test_nodes_exit_2_naming_a_bad_parameter(module, param, message):
    result = exit_of_bad_parameter(module, param)
    assert result.returncode == 2 and message in result.stderr, result.stderr
