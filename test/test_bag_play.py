"""replay_node's helpers: publishers per bag topic, the wait for the graph's subscribers, pacing by bag time."""

import threading
import time

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

import rclpy  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_sync_node import open_free_domain  # noqa: E402

from mvpose_ros.ros.bag_play import bag_publishers, paced, wait_for_subscribers  # noqa: E402


def test_paced_keeps_order_waits_for_bag_time_and_stops():
    messages = [("/a", 1_000_000_000, b"1"), ("/b", 1_100_000_000, b"2"), ("/a", 1_200_000_000, b"3")]
    stop = threading.Event()
    assert list(paced(iter(messages), 1_000_000_000, 0.0, stop)) == messages  # rate 0: no waiting
    start = time.monotonic()
    got = list(paced(iter(messages), 1_000_000_000, 4.0, stop))  # 0.2 s of bag time at 4x
    assert got == messages and time.monotonic() - start >= 0.045
    late = list(paced(iter(messages), 900_000_000, 1e9, stop))  # an origin before the messages: none early
    assert late == messages
    taken = []
    for item in paced(iter(messages), 1_000_000_000, 0.0, stop):
        taken.append(item)
        stop.set()
    assert taken == messages[:1]


def test_publishers_follow_remaps_and_missing_types_are_skipped_not_fatal():
    did, context, node, executor = open_free_domain("bag_play_publishers")
    try:
        topics = {"/a": ("std_msgs/msg/String", []), "/b": ("nonexistent_msgs/msg/Thing", []),
                  "/c": ("std_msgs/msg/String", [])}
        pubs, skipped = bag_publishers(node, topics, {"/a": "/renamed"})
        assert sorted(pubs) == ["/a", "/c"] and pubs["/a"].topic_name == "/renamed"
        assert list(skipped) == ["/b"] and "nonexistent_msgs/msg/Thing" in skipped["/b"]
        stop = threading.Event()
        start = time.monotonic()
        wait_for_subscribers(pubs, {"/a": 1}, stop, timeout=0.3)  # nobody subscribes: the timeout ends it
        assert time.monotonic() - start >= 0.29
        listener = rclpy.create_node("bag_play_listener", context=context)
        listener.create_subscription(String, "/renamed", lambda msg: None, 10)
        deadline = time.monotonic() + 10
        while pubs["/a"].get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        start = time.monotonic()
        wait_for_subscribers(pubs, {"/a": 1, "/b": 3, "/elsewhere": 2}, stop, timeout=30.0)  # unplayed: not waited
        assert time.monotonic() - start < 5.0
        stop.set()
        start = time.monotonic()
        wait_for_subscribers(pubs, {"/c": 1}, stop, timeout=30.0)
        assert time.monotonic() - start < 5.0
        listener.destroy_node()
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
