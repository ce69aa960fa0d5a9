"""Compressed images through the ROS graph over real DDS: sync_node in its own process forwarding JPEG bytes,
the whole graph on a JPEG bag with a corrupt image, and a recording that `mvpose quality` reads alone.

Run as a script (``python test_compressed_graph.py '<json plan>'``) this file is the camera publisher.
"""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

import rclpy  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CameraInfo, CompressedImage  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from mvpose_ros.io.image_codec import JPEG_FORMAT, decode_compressed, encode_jpeg  # noqa: E402

BASE_NS = 7_000 * 1_000_000_000


def frame_jpeg(frame: int, camera: int) -> bytes:
    """The JPEG camera ``camera`` sends at ``frame``: a 64x48 gradient marked by frame and camera."""
    pixels = np.zeros((48, 64, 3), np.uint8)
    pixels[..., 0] = 4 * frame
    pixels[..., 1] = 60 * camera
    pixels[..., 2] = np.arange(64, dtype=np.uint8)[None] * 3
    return encode_jpeg(pixels, 90)


def publish_cameras(plan):
    """Child process: CompressedImage + CameraInfo per camera and frame; ``bad`` frames send a GIF."""
    from mvpose_ros.core.geometry.camera import Camera
    from mvpose_ros.ros.convert import camera_to_camera_info
    from mvpose_ros.ros.sync import ns_to_stamp

    camera = Camera(K=[[60, 0, 32], [0, 60, 24], [0, 0, 1]], R=np.eye(3), t=np.zeros(3), width=64, height=48)
    with rclpy.init():
        node = rclpy.create_node("compressed_cameras")
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        pubs = [(node.create_publisher(CompressedImage, f"{c}/image_raw/compressed", qos),
                 node.create_publisher(CameraInfo, f"{c}/camera_info", qos)) for c in plan["cameras"]]
        deadline = time.monotonic() + 60  # discovery on a loaded host can take many seconds
        while any(p.get_subscription_count() == 0 for pair in pubs for p in pair) and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.3)
        for frame in range(plan["frames"]):
            stamp = ns_to_stamp(BASE_NS + frame * round(plan["period"] * 1e9))
            for k, cam in enumerate(plan["cameras"]):
                msg = CompressedImage(format=JPEG_FORMAT, data=frame_jpeg(frame, k))
                if frame in plan["bad"].get(cam, []):
                    msg.data = b"GIF89a" + bytes(msg.data)[6:]
                msg.header.stamp, msg.header.frame_id = stamp, f"{cam}_optical_frame"
                pubs[k][0].publish(msg)
                pubs[k][1].publish(camera_to_camera_info(camera, stamp))
            time.sleep(plan["period"])
        time.sleep(0.5)
        node.destroy_node()


def test_sync_node_forwards_jpeg_bytes_and_names_a_corrupt_one(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from ros_harness import REPO, RosDomain, start_node, stop

    cams = ["cam_0", "cam_1", "cam_2"]
    plan = {"cameras": cams, "frames": 20, "period": 0.03, "bad": {"cam_2": [6]}}
    ros = RosDomain("compressed_sync")
    node = ros.node
    got = {"images": {c: [] for c in cams}, "sets": [], "status": [], "diagnostics": []}
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    for cam in cams:
        node.create_subscription(CompressedImage, f"/{cam}/sync/image_raw/compressed",
                                 lambda raw, c=cam: got["images"][c].append(raw), qos, raw=True)
    node.create_subscription(String, "/sync/sets", lambda m: got["sets"].append(json.loads(m.data)), qos)
    node.create_subscription(String, "/sync/status", lambda m: got["status"].append(json.loads(m.data)),
                             QoSProfile(depth=200, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: got["diagnostics"].extend(m.status), qos)
    params = {"cameras": cams, "slop": 0.005, "camera_timeout": 5.0, "input_qos": "reliable", "status_period": 0.1,
              "image_transport": "compressed"}
    args = [a for k, v in params.items() for a in ("-p", f"{k}:={json.dumps(v)}")]
    sync = start_node("sync_node", args, ros.env, tmp_path / "sync.log")
    publisher = None
    try:
        ros.spin_until(lambda: node.count_publishers("/sync/sets") or sync.poll() is not None, 60)
        assert node.count_publishers("/sync/sets"), (tmp_path / "sync.log").read_text()
        publisher = subprocess.Popen([sys.executable, __file__, json.dumps(plan)], env=ros.env, cwd=REPO,
                                     stdout=open(tmp_path / "publisher.log", "w+"), stderr=subprocess.STDOUT)
        ros.spin_until(lambda: publisher.poll() is not None and got["status"]
                       and got["status"][-1]["sets_emitted"] == 19, 90, step=0.02)
        assert publisher.poll() == 0, (tmp_path / "publisher.log").read_text() + (tmp_path / "sync.log").read_text()
    finally:
        for proc in (publisher, sync):
            if proc is not None:
                stop(proc)
        ros.close()
    text = (tmp_path / "sync.log").read_text()
    frames = [f for f in range(20) if f != 6]
    assert [s["stamp_ns"] for s in got["sets"]] == [BASE_NS + f * 30_000_000 for f in frames], text
    for k, cam in enumerate(cams):
        msgs = [deserialize_message(raw, CompressedImage) for raw in got["images"][cam]]
        assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs] == [s["stamp_ns"] for s in
                                                                                       got["sets"]]
        assert all(m.format == JPEG_FORMAT and m.header.frame_id == f"{cam}_optical_frame" for m in msgs)
        assert [bytes(m.data) for m in msgs] == [frame_jpeg(f, k) for f in frames]  # the bytes, untouched
        assert int(decode_compressed(msgs[3].data, msgs[3].format)[0, 0, 1]) == pytest.approx(60 * k, abs=3)
    status = got["status"][-1]
    assert status["invalid"] == {"cam_0": 0, "cam_1": 0, "cam_2": 1}
    assert "/cam_2/image_raw/compressed: compressed image of" in text and "neither JPEG nor PNG" in text
    mine = [s for s in got["diagnostics"] if s.name == "mvpose_ros/sync_node"]
    warned = [s for s in mine if s.level == b"\x01" and "1 invalid" in s.message]
    assert warned, [(s.level, s.message) for s in mine]
    assert {kv.key: kv.value for kv in mine[-1].values}["invalid.cam_2"] == "1"


def _corrupt_bag(src, dst, topic, index):
    """``src`` copied to ``dst`` with the ``index``-th message of ``topic`` cut to a third (a truncated JPEG)."""
    from test_compressed_images import _rewrite, corrupt_jpeg

    _rewrite(src, dst, lambda t, k, raw: corrupt_jpeg(raw) if (t, k) == (topic, index) else raw)


def test_graph_on_a_jpeg_bag_survives_a_corrupt_image(tmp_path, monkeypatch, capfd):
    """A 2D stage that reads pixels (a small network) on a JPEG bag with one truncated image of cam_1."""
    import torch
    import yaml
    from test_graph_processes import write_bag
    from test_graph_run import free_domain

    from mvpose_ros.core.fusion import build_model, save_checkpoint
    from mvpose_ros.ros.graph import run_graph

    torch.manual_seed(0)
    config = {"backbone": {"depth": 18, "base_width": 8, "deconv_layers": 2, "deconv_filters": 16}}
    save_checkpoint(tmp_path / "tiny.pt", build_model(config))
    params = {"fusion_node": {"ros__parameters": {"source": "network", "checkpoint": str(tmp_path / "tiny.pt"),
                                                  "input_width": 128, "input_height": 128}},
              "rpsm_node": {"ros__parameters": {"method": "triangulation"}},
              # slow sets are waited for, as `mvpose demo` does for a network: on a loaded host torch's OpenMP
              # workers spin-wait and one forward took 1-6 s (so 2 s in flight lost 5 of 8 sets)
              "replay_node": {"ros__parameters": {"in_flight_timeout": 120.0}}}
    (tmp_path / "graph.yaml").write_text(yaml.safe_dump(params))
    write_bag(tmp_path / "scene", 8)
    _corrupt_bag(tmp_path / "scene", tmp_path / "bad", "/cam_1/image_raw/compressed", 3)
    free_domain(monkeypatch, "compressed_graph")
    summary = run_graph(tmp_path / "graph.yaml", tmp_path / "bad", None, 2, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    assert summary["frames_in"] == 8 and summary["poses_out"] == 7, summary
    assert summary["fusion_dropped"] == {"bad_image": 1}
    assert summary["invalid"]["fusion"] == {"cam_0": 0, "cam_1": 1, "cam_2": 0, "cam_3": 0}
    assert "/cam_1/sync/image_raw/compressed: JPEG of" in capfd.readouterr().err  # the log names the topic


def test_a_recording_is_self_contained_for_quality(tmp_path, monkeypatch, capsys):
    """`mvpose run --record` keeps no images but the rig and 2D topics: `mvpose quality REC` works alone, with
    the same figures as with the played bag beside it."""
    from rosbags.rosbag2 import Reader
    from test_graph_processes import write_bag
    from test_graph_run import free_domain

    from mvpose_ros.cli import main

    write_bag(tmp_path / "scene", 8)
    free_domain(monkeypatch, "self_contained")
    assert main(["run", "--bag", str(tmp_path / "scene"), "--record", str(tmp_path / "rec"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["poses_out"] == 8
    with Reader(tmp_path / "rec") as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        rig = next(c for c in reader.connections if c.topic == "/rig/calibration")
        latched = [q.durability.name for q in rig.ext.offered_qos_profiles]
    assert not [t for t in counts if "image_raw" in t]  # no camera images copied
    assert counts["/rig/calibration"] == 1 and latched == ["TRANSIENT_LOCAL"]
    assert counts["/human_pose_3d"] == 8 and counts["/cam_3/keypoints_2d_gt"] == 8
    assert counts["/human_pose_3d/ground_truth"] == 8
    try:  # /tf_static too where rclpy has its type (tf2_msgs is not on PyPI): else it is listed as skipped
        import tf2_msgs.msg  # noqa: F401
        assert counts["/tf_static"] == 1
    except ImportError:
        assert summary["recorded"]["skipped_topics"] == ["/tf_static"]
    assert main(["quality", str(tmp_path / "rec"), "--json"]) == 0
    alone = json.loads(capsys.readouterr().out)
    assert alone["frames"] == 8 and alone["detections"] == "bag" and alone["pose_rate"] == 1.0
    assert main(["quality", str(tmp_path / "rec"), "--input", str(tmp_path / "scene"), "--json"]) == 0
    beside = json.loads(capsys.readouterr().out)
    assert {k: v for k, v in alone.items() if k != "bag"} == {k: v for k, v in beside.items() if k != "bag"}
    # asked for, the synchronized images are recorded too (here JPEG, as the bag holds them)
    free_domain(monkeypatch, "self_contained_images")
    assert main(["run", "--bag", str(tmp_path / "scene"), "--record", str(tmp_path / "rec_images"),
                 "--record-images", "--json"]) == 0
    with Reader(tmp_path / "rec_images") as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/cam_2/sync/image_raw/compressed"] == 8 and counts["/cam_2/sync/image_raw"] == 0


if __name__ == "__main__":
    publish_cameras(json.loads(sys.argv[1]))
