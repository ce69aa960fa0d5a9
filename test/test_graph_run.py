"""`mvpose run`: the whole graph in one process on a real-format synthetic bag, recording its outputs."""

import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from mvpose_ros.ros.qos import use_shm_profile  # noqa: E402

# this process's participants use the graph's transports too (set before any context exists): the
# builtin profile's UDP fragments of large messages get lost on a busy host and wait for a heartbeat
use_shm_profile()

from test_graph_processes import write_bag  # noqa: E402
from test_sync_node import REPO, open_free_domain  # noqa: E402

from mvpose_ros.cli import main  # noqa: E402


def free_domain(monkeypatch, name):
    did, context, node, executor = open_free_domain(name)
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(did))


def test_mvpose_run_plays_the_bag_through_the_graph_and_records(tmp_path, monkeypatch, capsys):
    from rosbags.rosbag2 import Reader

    from mvpose_ros.io.bag_schema import typestore

    bag, record = tmp_path / "scene", tmp_path / "out"
    write_bag(bag, 12)
    free_domain(monkeypatch, "graph_run")
    assert main(["run", "--config", str(REPO / "config" / "graph.yaml"), "--bag", str(bag), "--record", str(record),
                 "--record-images", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames_in"] == 12 and summary["poses_out"] == 12 and summary["sets_dropped"] == 0
    assert 0 < summary["latency_ms_median"] <= summary["latency_ms_p95"]
    assert summary["mpjpe_mm"] < 40.0 and summary["cameras"] == ["cam_0", "cam_1", "cam_2", "cam_3"]
    with Reader(record) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts["/human_pose_3d"] == 12 and counts["/cam_3/heatmaps"] == 12
        assert counts["/human_pose_3d/markers"] == 12 and counts["/cam_0/sync/image_raw/compressed"] == 12  # JPEG bag
        conn = next(c for c in reader.connections if c.topic == "/human_pose_3d")
        poses = [typestore().deserialize_cdr(raw, conn.msgtype) for _, _, raw in reader.messages([conn])]
    assert all(len(p.poses) == 17 and p.header.frame_id == "world" for p in poses)
    stamps = [p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in poses]
    assert stamps == sorted(stamps) and np.all(np.diff(stamps) == 10**8)  # 10 fps, original stamps


def test_mvpose_run_errors_are_one_line_exit_2(tmp_path):
    result = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "run", "--bag", str(tmp_path / "nope")],
                            capture_output=True, text=True, timeout=180, cwd=REPO)
    assert result.returncode == 2 and result.stderr.strip().count("\n") == 0
    assert "mvpose run: error:" in result.stderr and "nope" in result.stderr
