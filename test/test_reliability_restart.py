"""A node killed mid-stream and started again rejoins the running graph; nothing else restarts.

This process runs a camera driver (real H36M S9 rig scaled to 64x48, real shipped motion as ground
truth), sync_node and fusion_node; rpsm_node (method triangulation) is a child process. It is killed
(SIGKILL, no clean shutdown) while sets keep flowing, then started again: poses must resume for
stamps after the restart, while sync_node and fusion_node kept running and counting throughout. The
restarted node then gets malformed set reports (bad input across processes): counted, logged, skipped.
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_sync_node import REPO, open_free_domain, stop  # noqa: E402

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def start_rpsm(env, params, log):
    args = [a for k, v in params.items() for a in ("-p", f"{k}:={json.dumps(v)}")]
    return subprocess.Popen([sys.executable, "-m", "mvpose_ros.ros.nodes.rpsm_node", "--ros-args", *args], env=env,
                            stdout=log, stderr=subprocess.STDOUT, cwd=REPO)


def test_rpsm_node_killed_and_restarted_rejoins(tmp_path):
    from bench_soak import node_params, prepare_frames, with_stamp

    from mvpose_ros.ros.nodes.fusion_node import FusionNode
    from mvpose_ros.ros.nodes.sync_node import SyncNode
    from mvpose_ros.ros.qos import shm_profile_path
    from mvpose_ros.ros.sync import stamp_ns

    frames = prepare_frames()
    params = node_params("triangulation")
    did, context, checker, executor = open_free_domain("reliability_restart")
    env = dict(os.environ, ROS_DOMAIN_ID=str(did), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               FASTDDS_DEFAULT_PROFILES_FILE=str(shm_profile_path()), PYTHONUNBUFFERED="1")
    nodes = [cls(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params[name].items()])
             for cls, name in ((SyncNode, "sync_node"), (FusionNode, "fusion_node"))]
    for node in nodes:
        executor.add_node(node)
    pubs = {topic: checker.create_publisher(kind, topic, QOS) for topic, kind, _ in frames[0]}
    bad_reports = checker.create_publisher(String, "/heatmaps/sets", QOS)
    got = {"poses": [], "fusion": [], "rpsm": []}
    checker.create_subscription(PoseArray, "/human_pose_3d", lambda m: got["poses"].append(stamp_ns(m)), QOS)
    checker.create_subscription(String, "/heatmaps/status", lambda m: got["fusion"].append(json.loads(m.data)), LATCHED)
    checker.create_subscription(String, "/human_pose_3d/status", lambda m: got["rpsm"].append(json.loads(m.data)),
                                LATCHED)
    sent, stop_flag = [], threading.Event()

    def drive():  # 20 sets/s, open loop: the cameras do not wait for anyone
        k = 0
        while not stop_flag.is_set():
            ns = 10**12 + k * 50_000_000
            for topic, _, raw in frames[k % len(frames)]:
                pubs[topic].publish(with_stamp(raw, ns))
            sent.append(ns)
            k += 1
            stop_flag.wait(0.05)

    def spin_until(cond, seconds, proc):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not cond():
            executor.spin_once(timeout_sec=0.02)
            assert proc.poll() is None or proc.returncode == -signal.SIGKILL, (tmp_path / "rpsm.log").read_text()
        return cond()

    log = open(tmp_path / "rpsm.log", "w+")
    rpsm_params = params["rpsm_node"] | {"set_timeout": 0.3}
    first = start_rpsm(env, rpsm_params, log)
    second = None
    thread = threading.Thread(target=drive, daemon=True)
    try:
        assert spin_until(lambda: checker.count_subscribers("/cam_0/heatmaps") > 0 and all(
            p.get_subscription_count() for p in pubs.values()), 60, first)  # start-up: slow on a loaded host
        thread.start()
        assert spin_until(lambda: len(got["poses"]) >= 10, 30, first), got["rpsm"][-1:]
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10)
        killed_at, poses_before = sent[-1], len(got["poses"])
        fusion_before = got["fusion"][-1]["sets_out"]
        spin_until(lambda: False, 1.0, first)  # the graph runs on without its 3D stage
        second = start_rpsm(env, rpsm_params, log)
        assert spin_until(lambda: sum(s > killed_at for s in got["poses"]) >= 10, 60, second), got["rpsm"][-1:]
        # bad input across processes: malformed set reports are counted and skipped, poses go on
        for data in ("{not json", json.dumps({"stamp_ns": "soon", "cameras": 3}), json.dumps([1, 2])):
            bad_reports.publish(String(data=data))
        marked = len(got["poses"])
        assert spin_until(lambda: len(got["poses"]) >= marked + 10 and got["rpsm"][-1]["invalid"].get(
            "heatmaps/sets") == 3, 20, second), got["rpsm"][-1:]
        stop_flag.set()
        thread.join(timeout=5)
        spin_until(lambda: bool(got["rpsm"]) and got["rpsm"][-1]["poses_out"] >= 10, 5, second)
    finally:
        stop_flag.set()
        for proc in (first, second):
            if proc is not None:
                stop(proc)
        executor.shutdown()
        for node in nodes + [checker]:
            node.destroy_node()
        context.try_shutdown()
    text = (tmp_path / "rpsm.log").read_text()
    assert first.returncode == -signal.SIGKILL and second.returncode == 0, text
    assert poses_before >= 10
    after = [s for s in got["poses"] if s > killed_at]
    assert len(after) >= 10 and after == sorted(after), after
    assert got["poses"][:poses_before] == sorted(got["poses"][:poses_before])
    # sync and fusion never restarted: fusion kept producing while rpsm was down and after it came back
    fusion = got["fusion"][-1]
    assert fusion["sets_out"] > fusion_before and fusion["invalid"] == {f"cam_{i}": 0 for i in range(4)}, fusion
    assert got["rpsm"][-1]["poses_out"] >= 10
    assert got["rpsm"][-1]["invalid"] == {f"cam_{i}": 0 for i in range(4)} | {"heatmaps/sets": 3}
    assert "/heatmaps/sets: malformed set report" in text
