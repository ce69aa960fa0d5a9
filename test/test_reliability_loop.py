"""A looping bag: replay_node with loop=true sends the same stamps again; the graph's sets continue.

replay_node -> sync_node -> fusion_node -> rpsm_node in this process (private ROS domain) on a real
rosbag2 file of the synthetic scene (real H36M S9 rig, real shipped motion). When the bag starts again
its stamps jump back: sync_node resets its queues (counted in ``resets``), the set assemblers start
over, and every frame of the second pass gets its pose again.
"""

import json
import time

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_graph_processes import write_bag  # noqa: E402
from test_reliability_soak import free_domain  # noqa: E402

FRAMES = 12  # 10 fps: 1.1 s of bag, more than sync_node's jump_back (1 s)


def test_looping_bag_sets_continue_after_the_loop(tmp_path):
    import rclpy

    from mvpose_ros.ros.graph import node_overrides
    from mvpose_ros.ros.nodes.fusion_node import FusionNode
    from mvpose_ros.ros.nodes.replay_node import ReplayNode
    from mvpose_ros.ros.nodes.rpsm_node import RpsmNode
    from mvpose_ros.ros.nodes.sync_node import SyncNode
    from mvpose_ros.ros.sync import stamp_ns

    bag = tmp_path / "scene"
    write_bag(bag, FRAMES)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=free_domain())
    cams = {"cameras": [f"cam_{i}" for i in range(4)]}
    nodes = [SyncNode(context=context, parameter_overrides=node_overrides(None, "sync_node", cams | {
                 "input_qos": "reliable", "status_period": 0.1})),
             FusionNode(context=context, parameter_overrides=node_overrides(None, "fusion_node", cams | {
                 "publish_preview": False, "heatmap_width": 32, "heatmap_height": 32})),
             RpsmNode(context=context, parameter_overrides=node_overrides(None, "rpsm_node", cams | {
                 "method": "triangulation", "status_period": 0.1}))]
    waits = [f"/cam_{i}/{t}" for i in range(4) for t in ("image_raw", "camera_info")] + [
        "/rig/calibration=2", "/human_pose_3d/ground_truth=1"]
    replay = ReplayNode(context=context, parameter_overrides=node_overrides(None, "replay_node", {
        "bag": str(bag), "rate": 0.0, "loop": True, "max_in_flight": 1, "start_delay": 0.3,
        "in_flight_timeout": 3.0, "wait_subscribers": ",".join(waits)}))
    nodes.append(replay)
    listener = rclpy.create_node("loop_listener", context=context)
    nodes.append(listener)
    poses, status = [], {}
    listener.create_subscription(PoseArray, "/human_pose_3d", lambda m: poses.append(stamp_ns(m)),
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    for key, topic in (("sync", "/sync/status"), ("rpsm", "/human_pose_3d/status")):
        listener.create_subscription(String, topic, lambda m, k=key: status.__setitem__(k, json.loads(m.data)), latched)
    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(poses) < 2 * FRAMES + 2:
            executor.spin_once(timeout_sec=0.01)
        replay.p["loop"] = False  # let the player thread end at the end of this pass
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
    finally:
        executor.shutdown()
        for node in reversed(nodes):
            node.destroy_node()
        context.try_shutdown()
    first = sorted(set(poses[:FRAMES]))
    assert len(first) == FRAMES and poses[:FRAMES] == first, poses
    second = poses[FRAMES:2 * FRAMES]
    assert second == first, poses  # the second pass: the same stamps again, every one of them
    assert replay.counts["loops"] >= 2 and replay.window.lost == 0, replay.counts
    assert status["sync"]["resets"] >= 2 and status["sync"]["sets_dropped"].get("time_jump", 0) == 0, status["sync"]
    assert status["rpsm"]["invalid"] == {f"cam_{i}": 0 for i in range(4)} and status["rpsm"]["sets_dropped"] == {}
