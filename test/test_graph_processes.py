"""The graph between real processes over real DDS: replay -> sync -> fusion -> rpsm (+ eval), each its own process.

A small synthetic bag (real H36M S9 calibration, the shipped real motion clip) is written in the test;
ground-truth heatmaps (64x64) make the 3D stage's error the only one, so the poses must come back
close to the bag's ground truth.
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
from ros_harness import REPO, NodeProcesses, RosDomain, quiet_for  # noqa: E402
from std_msgs.msg import String  # noqa: E402

CAMS = ["cam_0", "cam_1", "cam_2", "cam_3"]


def write_bag(path, frames, cut=None, image_format="jpeg"):
    """Synthetic bag at 10 fps (stride 5 of the 50 fps clip), images scaled 0.25 (JPEG, or ``image_format``
    "raw"); ``cut`` = (camera, frame): that camera's messages stop from that frame on (the bag is copied
    without them)."""
    from rosbags.rosbag2 import Reader, Writer

    from mvpose_ros.io.synthetic import SyntheticScene, load_motion, resolve_rig, write_synthetic_bag

    scene = SyntheticScene(resolve_rig("h36m:S9").scaled(0.25), load_motion())
    full = path if cut is None else path.with_name(path.name + "_full")
    write_synthetic_bag(full, scene, num_frames=frames, stride=5, image_format=image_format)
    if cut is None:
        return
    cam, frame = cut
    stop_ns = scene.stamp_ns(frame * 5)
    with Reader(full) as reader, Writer(path, version=Writer.VERSION_LATEST) as writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest,
                                             offered_qos_profiles=c.ext.offered_qos_profiles)
                 for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            if not (conn.topic.startswith(f"/{cam}/") and stamp >= stop_ns):
                writer.write(conns[conn.id], stamp, raw)


def run_pipeline(name, bag, tmp_path, sync_params, wait_s=90.0):
    """Start the graph's processes, replay ``bag`` at 2x, collect poses, ground truth and status."""
    from mvpose_ros.ros.markers import pose_array_to_numpy
    from mvpose_ros.ros.sync import stamp_ns

    ros = RosDomain(name)
    node = ros.node
    got = {"poses": {}, "gt": {}, "status": [], "sync": [], "sync_sets": [], "heatmap_sets": []}
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(PoseArray, "/human_pose_3d",
                             lambda m: got["poses"].setdefault(stamp_ns(m), pose_array_to_numpy(m)), qos)
    node.create_subscription(PoseArray, "/human_pose_3d/ground_truth",
                             lambda m: got["gt"].setdefault(stamp_ns(m), pose_array_to_numpy(m)), qos)
    node.create_subscription(String, "/human_pose_3d/status", lambda m: got["status"].append(json.loads(m.data)),
                             latched)
    node.create_subscription(String, "/sync/status", lambda m: got["sync"].append(json.loads(m.data)), latched)
    node.create_subscription(String, "/sync/sets", lambda m: got["sync_sets"].append(json.loads(m.data)), qos)
    node.create_subscription(String, "/heatmaps/sets", lambda m: got["heatmap_sets"].append(json.loads(m.data)), qos)
    common = ["--params-file", str(REPO / "config" / "graph.yaml")]
    cams = ["-p", f"cameras:={json.dumps(CAMS)}"]
    specs = {
        "sync": ["sync_node", *cams, "-p", "input_qos:=reliable"] + [a for k, v in sync_params.items()
                                                                      for a in ("-p", f"{k}:={v}")],
        "fusion": ["fusion_node", *cams, "-p", "camera_timeout:=0.3"],
        "rpsm": ["rpsm_node", *cams, "-p", "camera_timeout:=0.3", "-p", "status_period:=0.1"],
        "eval": ["eval_node", "-p", f"output_dir:={tmp_path / 'eval'}"],
    }
    procs = NodeProcesses(ros.env, tmp_path)
    try:
        for key, (module, *params) in specs.items():
            procs.start(key, module, [*common, *params])
        ready = ["/cam_0/sync/image_raw", "/cam_0/heatmaps", "/human_pose_3d"]
        # rpsm_node publishes once its numba kernels are ready (it waits up to 120 s for them) plus start-up
        assert ros.spin_until(lambda: all(node.count_publishers(t) for t in ready), 240, alive=procs.alive), \
            procs.logs()
        # play once every subscriber matched: sync (cameras), fusion + eval + this test (ground truth), rig users
        waits = ",".join([f"/{c}/{t}" for c in CAMS for t in ("image_raw", "camera_info")]
                         + ["/human_pose_3d/ground_truth=3", "/rig/calibration=2"])
        replay = procs.start("replay", "replay_node", [*common, "-p", f"bag:={bag}", "-p", "rate:=2.0", "-p",
                                                       "start_delay:=0.2", "-p", f"wait_subscribers:={waits}"])
        ros.spin_until(lambda: replay.poll() is not None, wait_s)  # the bag played
        ros.spin_until(quiet_for(3.0, lambda: len(got["poses"])), wait_s)  # and no new pose for 3 s
    finally:
        procs.stop()
        ros.close()
    got["log"] = procs.logs()
    got["returncodes"] = procs.returncodes()
    return got


def errors_mm(got):
    common = sorted(set(got["poses"]) & set(got["gt"]))
    pred = np.stack([got["poses"][s] for s in common])
    gt = np.stack([got["gt"][s] for s in common])
    return np.linalg.norm(pred - gt, axis=-1) * 1000, common


def test_replay_sync_fusion_rpsm_eval_as_processes(tmp_path):
    bag = tmp_path / "scene"
    write_bag(bag, 20)
    got = run_pipeline("graph_pipeline", bag, tmp_path, {"camera_timeout": 1.0})
    assert all(code == 0 for code in got["returncodes"].values()), got["log"]
    assert len(got["gt"]) == 20 and len(got["poses"]) == 20, got["log"]
    errors, _ = errors_mm(got)
    assert errors.shape == (20, 17) and np.all(np.isfinite(errors))
    assert errors.mean() < 40.0 and np.percentile(errors, 95) < 80.0
    status = got["status"][-1]
    assert status["poses_out"] == 20 and status["invalid"] == dict.fromkeys(CAMS, 0)
    report = json.loads((tmp_path / "eval" / "eval.json").read_text())
    # the report rounds to 0.001 mm; the RPSM on clean maps is now ~1e-5 mm, so half that step is the bound
    assert report["frames"] == 20 and report["mpjpe_mm"] == pytest.approx(errors.mean(), rel=1e-3, abs=5e-4)
    assert list(report["per_action_mm"]) == ["h36m_S11_walking_1_500", "Average", "AllFrames"]
    assert set(report["per_joint_mm"]) >= {"pelvis", "head", "r_wrist"}
    assert "| pelvis |" in (tmp_path / "eval" / "eval.md").read_text()


def test_camera_stopping_mid_stream_degrades_but_the_graph_goes_on(tmp_path):
    bag = tmp_path / "cut"
    write_bag(bag, 30, cut=("cam_3", 10))
    got = run_pipeline("graph_degraded", bag, tmp_path, {"camera_timeout": 0.3, "min_cameras": 2,
                                                         "status_period": 0.1})
    assert all(code == 0 for code in got["returncodes"].values()), got["log"]
    errors, stamps = errors_mm(got)
    assert len(stamps) >= 27, got["log"]  # at most the sets around the cut are lost
    assert np.all(np.isfinite(errors)) and errors.mean() < 40.0
    assert any(s["degraded"] == ["cam_3"] for s in got["sync"])
    assert any(s["degraded"] == ["cam_3"] for s in got["status"])
    assert got["status"][-1]["poses_out"] == len(got["poses"])
