"""Overload: heatmap sets offered to rpsm_node far faster than it estimates them.

The node (in this process, private ROS domain) must stay bounded, let the newest data win, and account
for every set it began (``sets_seen``): a pose or a counted drop. Sets overwritten in the keep-last
DDS histories before the node saw any part of them are invisible to rclpy (no event for it): offered -
``sets_seen``; the test checks that the flood really overloaded the node.
Heatmaps are ground-truth Gaussians of the real shipped motion seen by the real H36M S9 rig.
"""

import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from test_reliability_soak import free_domain  # noqa: E402


def test_flooded_rpsm_node_stays_bounded_keeps_newest_and_counts_every_set():
    from bench_overload import flood_rpsm

    r = flood_rpsm(1000.0, 1000, "rpsm", domain=free_domain())
    assert r["sets_offered"] == 1000
    assert r["seen_accounted"], r  # every set the node began: a pose, a counted drop, or pending
    assert r["pending_at_end"] == 0 and r["poses_out"] + r["dropped_counted"] == r["sets_seen"] <= 1000, r
    assert r["overwritten_before_node"] > 100 and r["poses_out"] < 900, r  # it really was overloaded
    assert r["node_poses_out"] == r["poses_out"] > 0
    assert r["newest_set_out"] and r["poses_in_stamp_order"], r
    assert r["max_pending_seen"] <= r["pending_bound"] == 30
    assert r["rss_after_mib"] - r["rss_before_mib"] < 40.0, r


def test_assembler_counts_a_set_whose_report_comes_after_newer_sets():
    from mvpose_ros.ros.stamp_sets import StampAssembler

    a = StampAssembler(["a", "b"], ("maps",), timeout=0.5)
    a.expect(2_000, ["a", "b"], 0.0)
    a.add(2_000, "a", "maps", 1, 0.0)
    assert [s.stamp_ns for s in a.add(2_000, "b", "maps", 1, 0.0)] == [2_000]
    assert a.expect(1_000, ["a", "b"], 0.01) == []  # set 1000 never seen: lost, counted
    assert a.expect(2_000, ["a", "b"], 0.01) == []  # a repeated report of a set already out: not a loss
    assert a.dropped == {"late_report": 1}
    for k in range(500):  # the record of finished stamps stays bounded
        a.expect(3_000 + k, ["a"], 0.02)
        a.add(3_000 + k, "a", "maps", 1, 0.02)
    assert len(a.finished) == a.finished.maxlen == 4 * a.max_pending and len(a.pending) == 0


def test_eval_node_without_ground_truth_stays_bounded_and_counts_unmatched():
    import json
    import time

    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from mvpose_ros.io.synthetic import load_motion
    from mvpose_ros.ros.markers import pose_array
    from mvpose_ros.ros.nodes.eval_node import MAX_WAITING, EvalNode
    from mvpose_ros.ros.sync import ns_to_stamp

    joints = load_motion().joints[0]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=free_domain())
    node = EvalNode(context=context)
    driver = rclpy.create_node("eval_driver", context=context)
    pub = driver.create_publisher(PoseArray, "/human_pose_3d", QoSProfile(depth=2000,
                                                                          reliability=ReliabilityPolicy.RELIABLE))
    status = []
    driver.create_subscription(String, "/eval/status", lambda m: status.append(json.loads(m.data)),
                               QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    executor = SingleThreadedExecutor(context=context)
    for n in (node, driver):
        executor.add_node(n)
    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not pub.get_subscription_count():
            executor.spin_once(timeout_sec=0.05)
        sent = MAX_WAITING + 150
        deadline = time.monotonic() + 20
        for k in range(sent):  # poses and no ground truth at all (e.g. a live rig with eval_node left on)
            pub.publish(pose_array(joints, ns_to_stamp(10**9 + k * 10**7)))
            while time.monotonic() < deadline and len(node.waiting["pose"]) + node.unmatched["pose"] <= k:
                executor.spin_once(timeout_sec=0.01)  # one at a time: the subscription's own depth is 50
        node.publish_status()
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
    finally:
        executor.shutdown()
        for n in (node, driver):
            n.destroy_node()
        context.try_shutdown()
    assert len(node.waiting["pose"]) == MAX_WAITING
    assert node.unmatched["pose"] == sent - MAX_WAITING
    assert min(node.waiting["pose"]) == 10**9 + (sent - MAX_WAITING) * 10**7  # the newest are the ones kept
    assert status[-1]["unmatched"]["pose"] == sent - MAX_WAITING and status[-1]["frames"] == 0
