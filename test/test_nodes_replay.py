"""replay_node as a real process: original stamps, /clock, remapping, topic selection, offset, latched rig."""

import json
import subprocess
import sys
import time

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from mvpose_ros.ros.qos import use_shm_profile  # noqa: E402

# this process's participants use the graph's transports too (set before any context exists): the
# builtin profile's UDP fragments of large messages get lost on a busy host and wait for a heartbeat
use_shm_profile()

from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from ros_harness import REPO, RosDomain, start_node, stop  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_graph_processes import write_bag  # noqa: E402


def test_replay_node_plays_with_original_stamps_clock_remap_and_latching(tmp_path):
    from mvpose_ros.ros.sync import stamp_ns

    bag = tmp_path / "scene"
    write_bag(bag, 10, image_format="raw")  # 10 fps: stamps 0.0 .. 0.9 s; raw Image (the test remaps it)
    ros = RosDomain("replay_node")
    node = ros.node
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = {"images": [], "gt": [], "clock": [], "status": [], "rig": []}
    node.create_subscription(Image, "/renamed/image", lambda m: got["images"].append((stamp_ns(m), m.encoding)), qos)
    node.create_subscription(PoseArray, "/human_pose_3d/ground_truth", lambda m: got["gt"].append(stamp_ns(m)), qos)
    node.create_subscription(Clock, "/clock", lambda m: got["clock"].append(m.clock.sec * 10**9 + m.clock.nanosec),
                             qos)
    node.create_subscription(String, "/replay/status", lambda m: got["status"].append(json.loads(m.data)), latched)
    args = ["-p", f"bag:={bag}", "-p", "rate:=4.0", "-p", "start_offset:=0.45",
            "-p", "remap:=/cam_0/image_raw:=/renamed/image",
            "-p", "topics:=/cam_0/image_raw,/rig/calibration,/human_pose_3d/ground_truth",
            "-p", "frame_topic:=/cam_0/image_raw", "-p", "wait_subscribers:=/human_pose_3d/ground_truth"]
    proc = start_node("replay_node", args, ros.env, tmp_path / "replay.log")
    try:
        # start-up, discovery and the play: slow on a loaded host
        ros.spin_until(lambda: got["status"] and got["status"][-1]["finished"], 90)
        # a subscriber joining after the end still gets the latched rig, as from a static broadcaster
        node.create_subscription(String, "/rig/calibration", lambda m: got["rig"].append(m.data), latched)
        ros.spin_until(lambda: got["rig"], 30)
    finally:
        stop(proc)
        ros.close()
    text = (tmp_path / "replay.log").read_text()
    expected = [k * 10**8 for k in range(5, 10)]  # the offset skips the first 0.45 s
    assert [s for s, _ in got["images"]] == expected and {e for _, e in got["images"]} == {"rgb8"}, text
    assert got["gt"] == expected
    assert got["clock"] == sorted(got["clock"]) and set(expected) <= set(got["clock"])
    status = got["status"][-1]
    assert status["frames"] == 5 and status["messages"] == 11 and status["finished"]
    assert len(got["rig"]) == 1 and "cameras:" in got["rig"][0]  # stamped 0: played despite the offset
    assert proc.returncode == 0, text


def test_replay_node_rejects_a_missing_bag_and_bad_remaps():
    from mvpose_ros.errors import MvposeError
    from mvpose_ros.ros.bag_play import parse_remaps, parse_waits, split_list

    assert parse_remaps(split_list("/a:=/b, /c:=/d")) == {"/a": "/b", "/c": "/d"}
    assert parse_waits(["/x=3", "/y"]) == {"/x": 3, "/y": 1}
    with pytest.raises(MvposeError, match="parameter 'remap': '/a' is not of the form"):
        parse_remaps(["/a"])
    with pytest.raises(MvposeError, match="wait_subscribers"):
        parse_waits(["/x=two"])
    result = subprocess.run([sys.executable, "-m", "mvpose_ros.ros.nodes.replay_node", "--ros-args", "-p",
                             "bag:=/nonexistent/bag"], capture_output=True, text=True, timeout=180, cwd=REPO)
    assert result.returncode == 2 and "parameter 'bag': '/nonexistent/bag' does not exist" in result.stderr
    assert result.stderr.startswith("replay_node: error:")


def test_in_flight_window_waits_for_poses_and_gives_up_on_lost_frames():
    import threading

    from mvpose_ros.ros.bag_play import InFlightWindow

    stop = threading.Event()
    window = InFlightWindow(limit=2, timeout=30.0)
    for stamp in (10, 20):
        window.wait_for_room(stop)  # room: returns at once
        window.record(stamp)
    assert len(window) == 2 and set(window.sent) == {10, 20}
    threading.Timer(0.05, window.answered, args=(15,)).start()  # a pose of stamp 15 answers frame 10 only
    window.wait_for_room(stop)
    assert [s for s, _ in window.pending] == [20] and window.lost == 0
    stop.set()
    window.record(30)
    window.wait_for_room(stop)  # full, but the player is stopping: returns
    assert len(window) == 2 and window.lost == 0
    window.answered(30)
    assert len(window) == 0

    stop.clear()
    short = InFlightWindow(limit=1, timeout=0.1)
    short.record(40)
    start = time.monotonic()
    short.wait_for_room(stop)  # nobody answers 40: given up after the timeout, counted lost
    assert time.monotonic() - start >= 0.1 and short.lost == 1 and len(short) == 0

    unlimited = InFlightWindow(limit=0, timeout=0.1)
    for stamp in range(5):
        unlimited.wait_for_room(stop)
        unlimited.record(stamp)
    assert len(unlimited) == 0 and len(unlimited.sent) == 5
