"""sync_node between real processes over real DDS: camera publishers -> sync_node -> this test.

Run as a script (``python test_sync_node.py '<json plan>'``) this file is the camera publisher.
"""

import glob
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

import rclpy  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from ros_harness import (  # noqa: E402, F401 - the shared DDS harness; other test modules import these from here
    REPO,
    RosDomain,
    domain_id,
    exit_of_bad_parameter,
    open_free_domain,
    start_node,
    stop,
)
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402

BASE_NS = 5_000 * 1_000_000_000


def plan_stamps(plan):
    """(cameras, frames) capture stamps in ns: a fixed period plus seeded jitter."""
    rng = np.random.default_rng(plan["seed"])
    jitter = rng.uniform(-plan["jitter"], plan["jitter"], (len(plan["cameras"]), plan["frames"]))
    frames = np.arange(plan["frames"]) * plan["period"]
    return (BASE_NS + np.round((frames[None] + jitter) * 1e9)).astype(np.int64)


def skipped(plan, cam, frame):
    if frame in plan.get("drop", {}).get(cam, []):
        return True
    gap = plan.get("silent", {}).get(cam)
    return gap is not None and gap[0] <= frame < gap[1]


def publish_cameras(plan):
    """Child process: publish 64x48 rgb8 frames + CameraInfo per camera, as the plan says."""
    from mvpose_ros.core.geometry.camera import Camera
    from mvpose_ros.ros.convert import array_to_image, camera_to_camera_info
    from mvpose_ros.ros.sync import ns_to_stamp

    stamps = plan_stamps(plan)
    camera = Camera(K=[[60, 0, 32], [0, 60, 24], [0, 0, 1]], R=np.eye(3), t=np.zeros(3), width=64, height=48)
    with rclpy.init():
        node = rclpy.create_node("camera_publisher")
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        pubs = [(node.create_publisher(Image, f"{c}/image_raw", qos),
                 node.create_publisher(CameraInfo, f"{c}/camera_info", qos)) for c in plan["cameras"]]
        deadline = time.monotonic() + 60  # discovery on a loaded host can take many seconds
        while any(p.get_subscription_count() == 0 for pair in pubs for p in pair) and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.3)
        for frame in range(plan["frames"]):
            for k, cam in enumerate(plan["cameras"]):
                if skipped(plan, cam, frame):
                    continue
                pixels = np.zeros((48, 64, 3), np.uint8)
                pixels[..., 0], pixels[..., 1] = frame, k
                stamp = ns_to_stamp(int(stamps[k, frame]))
                image = array_to_image(pixels, "rgb8", f"{cam}_optical_frame", stamp)
                if frame in plan.get("bad", {}).get(cam, []):
                    image.encoding = "bogus"
                pubs[k][0].publish(image)
                pubs[k][1].publish(camera_to_camera_info(camera, stamp))
            time.sleep(plan["period"])
        time.sleep(0.5)
        node.destroy_node()


def shm_segments():
    """(size, mtime) of the Fast DDS shared-memory files now; other processes may remove them meanwhile."""
    found = []
    for path in glob.glob("/dev/shm/fastdds_*"):
        try:
            found.append((os.path.getsize(path), os.path.getmtime(path)))
        except FileNotFoundError:
            continue
    return found


def run_graph(name, plan, params, tmp_path):
    """Start sync_node, then the publisher; collect what sync_node publishes until the status settles."""
    from mvpose_ros.ros.convert import image_to_array
    from mvpose_ros.ros.sync import stamp_ns

    ros = RosDomain(name)
    node, executor = ros.node, ros.executor
    got = {"images": {c: [] for c in plan["cameras"]}, "infos": {c: [] for c in plan["cameras"]}, "sets": [],
           "status": [], "shm_64mib": False}
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    for cam in plan["cameras"]:
        node.create_subscription(Image, f"/{cam}/sync/image_raw",
                                 lambda m, c=cam: got["images"][c].append((stamp_ns(m), image_to_array(m))), qos)
        node.create_subscription(CameraInfo, f"/{cam}/sync/camera_info",
                                 lambda m, c=cam: got["infos"][c].append(stamp_ns(m)), qos)
    node.create_subscription(String, "/sync/sets", lambda m: got["sets"].append(json.loads(m.data)), qos)
    node.create_subscription(String, "/sync/status", lambda m: got["status"].append(json.loads(m.data)),
                             QoSProfile(depth=200, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    overrides = [f"{k}:={json.dumps(v)}" for k, v in params.items()]
    args = ["--params-file", str(REPO / "config" / "graph.yaml")] + [a for o in overrides for a in ("-p", o)]
    started = time.time()
    sync = start_node("sync_node", args, ros.env, tmp_path / "sync.log")
    publisher = None
    try:
        outputs = ["/sync/sets"] + [f"/{c}/sync/image_raw" for c in plan["cameras"]]
        ros.spin_until(lambda: sync.poll() is not None or all(node.count_publishers(t) for t in outputs), 60)
        assert sync.poll() is None, (tmp_path / "sync.log").read_text()
        assert all(node.count_publishers(t) for t in outputs), (tmp_path / "sync.log").read_text()
        publisher = subprocess.Popen([sys.executable, __file__, json.dumps(plan)], env=ros.env, cwd=REPO,
                                     stdout=open(tmp_path / "publisher.log", "w+"), stderr=subprocess.STDOUT)
        # Settled: the publisher is done, sync_node's status counts the sets received here, and neither has
        # changed for 1 s (a sync_node lagging behind on a loaded host still has frames to take).
        publish_end = changed = time.monotonic()
        deadline, seen = publish_end + 90, None
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            got["shm_64mib"] |= any(size >= 64 * 2**20 and mtime >= started - 1 for size, mtime in shm_segments())
            settled = got["status"] and got["status"][-1]["sets_emitted"] == len(got["sets"])
            now = (len(got["sets"]), {k: v for k, v in got["status"][-1].items() if k != "last_skew_s"}
                   if got["status"] else None)
            if now != seen:
                seen, changed = now, time.monotonic()
            if publisher.poll() is None:
                publish_end = time.monotonic()
            elif settled and time.monotonic() > max(publish_end + 0.3, changed + 1.0):
                break
        assert publisher.poll() == 0, (tmp_path / "publisher.log").read_text()
    finally:
        for proc in (publisher, sync):
            if proc is not None:
                stop(proc)
        ros.close()
    got["log"] = (tmp_path / "sync.log").read_text() + (tmp_path / "publisher.log").read_text()
    assert sync.returncode == 0, got["log"]
    return got


def test_four_cameras_synchronized_across_processes(tmp_path):
    cams = ["cam_0", "cam_1", "cam_2", "cam_3"]
    plan = {"cameras": cams, "frames": 30, "period": 0.02, "jitter": 0.003, "seed": 3,
            "drop": {"cam_1": [7]}, "bad": {"cam_2": [15]}}
    slop = 0.008
    got = run_graph("four_cameras", plan, {"cameras": cams, "slop": slop, "queue_size": 10, "camera_timeout": 5.0,
                                            "input_qos": "reliable", "status_period": 0.1}, tmp_path)
    stamps = plan_stamps(plan)
    expected_frames = [f for f in range(30) if f not in (7, 15)]
    assert len(got["sets"]) == len(expected_frames), got["log"]
    for frame, report in zip(expected_frames, got["sets"]):
        capture = {c: int(stamps[k, frame]) for k, c in enumerate(cams)}
        assert report["capture_stamps_ns"] == capture and report["missing"] == []
        assert report["stamp_ns"] == min(capture.values())
        assert report["skew_s"] == pytest.approx((max(capture.values()) - min(capture.values())) * 1e-9)
        assert report["skew_s"] <= slop
    shared = [r["stamp_ns"] for r in got["sets"]]
    for k, cam in enumerate(cams):
        assert [s for s, _ in got["images"][cam]] == shared and got["infos"][cam] == shared
        pixels = np.stack([p for _, p in got["images"][cam]])
        assert pixels.shape == (len(shared), 48, 64, 3)
        np.testing.assert_array_equal(pixels[:, 0, 0, :2], np.array([[f, k] for f in expected_frames]))
    status = got["status"][-1]
    assert status["sets_emitted"] == 28 and status["sets_dropped"] == {"no_match": 2}
    drops = {c: sum(status["messages_dropped"][c].values()) for c in cams}
    assert drops == {"cam_0": 2, "cam_1": 1, "cam_2": 2, "cam_3": 2}  # cam_2: frame 7 + the unpaired info of 15
    assert status["invalid"] == {"cam_0": 0, "cam_1": 0, "cam_2": 1, "cam_3": 0} and status["degraded"] == []
    assert "/cam_2/image_raw" in got["log"] and "bogus" in got["log"]
    assert "XMLPARSER" not in got["log"], got["log"]
    if glob.glob("/dev/shm/fastdds_*"):
        assert got["shm_64mib"], "no 64 MiB Fast DDS shared-memory segment appeared"


def test_silent_camera_is_reported_degraded_and_sets_continue(tmp_path):
    cams = ["cam_0", "cam_1", "cam_2"]
    plan = {"cameras": cams, "frames": 60, "period": 0.02, "jitter": 0.002, "seed": 5, "silent": {"cam_2": [15, 45]}}
    got = run_graph("silent_camera", plan, {"cameras": cams, "slop": 0.008, "queue_size": 20, "min_cameras": 2,
                                             "camera_timeout": 0.25, "input_qos": "reliable",
                                             "status_period": 0.05}, tmp_path)
    stamps = plan_stamps(plan)
    by_frame = {int(np.argmin(np.abs(stamps[0] - r["capture_stamps_ns"]["cam_0"]))): r for r in got["sets"]}
    assert all(by_frame[f]["missing"] == [] for f in range(15)), got["log"]
    assert all(by_frame[f]["missing"] == ["cam_2"] for f in range(16, 44))
    assert all(by_frame[f]["missing"] == [] for f in range(47, 60))
    degraded = [s["degraded"] for s in got["status"]]
    first = degraded.index(["cam_2"])
    assert [] in degraded[first:]  # recovered when cam_2 came back
    # the publisher has exited: in the end every camera is silent, and nothing was lost on the way
    assert degraded[-1] == cams and got["status"][-1]["sets_emitted"] == len(got["sets"])
    assert len(got["images"]["cam_2"]) == sum(1 for r in got["sets"] if "cam_2" in r["cameras"])


def test_shm_profile_is_found_and_only_set_when_the_user_did_not():
    import xml.etree.ElementTree as ET

    from mvpose_ros.ros.qos import PROFILES_ENV, shm_profile_path, use_shm_profile

    env = {}
    path = Path(use_shm_profile(env))
    assert env[PROFILES_ENV] == str(path) and path == shm_profile_path() and path.is_file()
    assert use_shm_profile({PROFILES_ENV: "/mine.xml"}) == "/mine.xml"
    assert use_shm_profile({PROFILES_ENV: ""}) == ""
    ns = {"d": "http://www.eprosima.com"}
    root = ET.parse(path).getroot()
    kinds = {t.findtext("d:transport_id", namespaces=ns): t for t in root.iterfind(".//d:transport_descriptor", ns)}
    shm = [t for t in kinds.values() if t.findtext("d:type", namespaces=ns) == "SHM"]
    assert len(shm) == 1 and int(shm[0].findtext("d:segment_size", namespaces=ns)) == 64 * 2**20
    participant = root.find(".//d:participant[@is_default_profile='true']", ns)
    used = [t.text for t in participant.iterfind("d:rtps/d:userTransports/d:transport_id", ns)]
    assert sorted(kinds[t].findtext("d:type", namespaces=ns) for t in used) == ["SHM", "UDPv4"]
    assert participant.findtext("d:rtps/d:useBuiltinTransports", namespaces=ns) == "false"


def test_message_checks_name_the_topic():
    from rclpy.serialization import serialize_message

    from mvpose_ros.core.geometry.camera import Camera
    from mvpose_ros.errors import MvposeError
    from mvpose_ros.ros.convert import array_to_image, camera_to_camera_info
    from mvpose_ros.ros.image_cdr import parse_image
    from mvpose_ros.ros.sync import camera_topics, check_camera_info

    camera = Camera(K=[[60, 0, 32], [0, 60, 24], [0, 0, 1]], R=np.eye(3), t=np.zeros(3), width=64, height=48)
    check_camera_info(camera_to_camera_info(camera), "/cam_0/camera_info")
    info = camera_to_camera_info(camera)
    info.k = [0.0] * 9
    with pytest.raises(MvposeError, match="/cam_0/camera_info.*'k'"):
        check_camera_info(info, "/cam_0/camera_info")
    info = camera_to_camera_info(camera)
    info.width = 0
    with pytest.raises(MvposeError, match="/cam_0/camera_info: CameraInfo has zero image size"):
        check_camera_info(info, "/cam_0/camera_info")
    image = array_to_image(np.zeros((4, 4, 3), np.uint8), "rgb8")  # sync_node reads images as serialized bytes
    parse_image(serialize_message(image), "/cam_0/image_raw")
    image.height = 40
    with pytest.raises(MvposeError, match="/cam_0/image_raw: image data"):
        parse_image(serialize_message(image), "/cam_0/image_raw")
    assert camera_topics("rig/cam_1")["sync_image"] == "rig/cam_1/sync/image_raw"
    with pytest.raises(MvposeError, match="parameter 'cameras': 'cam 1'"):
        camera_topics("cam 1")


def test_cameras_whose_image_and_camera_info_sizes_disagree_leave_the_set():
    from types import SimpleNamespace as Sized

    from mvpose_ros.ros.sync import SyncSet, without_size_mismatches

    good, small = (Sized(width=64, height=48), Sized(width=64, height=48)), (Sized(width=32, height=48),
                                                                              Sized(width=64, height=48))
    cams = ("cam_0", "cam_1", "cam_2")
    sized, left_out = without_size_mismatches(SyncSet(10, (10, 12, None), (small, good, None)), cams)
    assert left_out == {"cam_0": "image is 32x48 but its camera_info says 64x48"}
    assert sized == SyncSet(12, (None, 12, None), (None, good, None))  # the set stamp: the earliest camera kept
    assert without_size_mismatches(SyncSet(10, (10, None, None), (small, None, None)), cams)[0] is None
    whole = SyncSet(10, (10, 11, 12), (good, good, good))
    assert without_size_mismatches(whole, cams) == (whole, {})


def test_sync_node_exits_2_on_a_bad_parameter():
    result = exit_of_bad_parameter("sync_node", "cameras:=['cam_0', 'cam_0']")
    assert result.returncode == 2 and "parameter 'cameras' must be non-empty and unique" in result.stderr


if __name__ == "__main__":
    publish_cameras(json.loads(sys.argv[1]))
