"""Bad input to the graph's nodes: each case is logged naming its topic, counted in status, and skipped.

sync_node and rpsm_node run in this process on a private rclpy Context + ROS domain, fed by real
publishers. Cameras are the real H36M S9 rig (shipped); heatmaps are ground-truth Gaussians of the real
shipped motion. Bad cases are spread over cameras (the warning is throttled per camera, 1 s) and
interleaved with good sets, then the stamps repeat, go back a little (late) and jump back (a looping bag).
"""

import json
import math
import time

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_sync_node import open_free_domain  # noqa: E402

CAMS = ["cam_0", "cam_1", "cam_2", "cam_3"]
STEP_NS = 200_000_000  # 0.2 s of stamp time between sets
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def spin(executor, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def overrides(values):
    return [Parameter(k, value=v) for k, v in values.items()]


def corrupt_info(info, case):
    """A CameraInfo made bad in one way."""
    if case == "k_zero":
        info.k = [0.0] * 9
    elif case == "k_nan":
        info.k = [math.nan] + list(info.k)[1:]
    elif case == "d_length":
        info.distortion_model, info.d = "plumb_bob", [0.1, 0.0, 0.0]
    elif case == "size_zero":
        info.width = 0
    elif case == "size_other":
        info.width, info.height = info.width // 2, info.height // 2
    return info


def corrupt_image(image, case):
    """An Image made bad in one way."""
    if case == "encoding":
        image.encoding = "bogus"
    elif case == "truncated":
        image.data = bytes(image.data)[: len(image.data) // 2]
    return image


# step -> (camera, case): sync_node inputs (image + camera_info); rpsm_node inputs (heatmaps + their info)
SYNC_CASES = {1: ("cam_0", "k_zero"), 2: ("cam_1", "k_nan"), 3: ("cam_2", "d_length"), 4: ("cam_3", "size_other"),
              6: ("cam_0", "encoding"), 7: ("cam_1", "truncated"), 8: ("cam_2", "size_zero")}
RPSM_CASES = {1: ("cam_0", "nan"), 2: ("cam_1", "inf"), 3: ("cam_2", "shape"), 4: ("cam_3", "joints"),
              6: ("cam_0", "encoding"), 7: ("cam_1", "k_zero"), 8: (None, "report")}
STEPS = 10  # then: step 10 repeats step 9 (duplicate), 11 re-sends step 5 (late), 12.. restart at step 0 (loop)
LOOP = 4


def stamp_of(step):
    return 10**9 + (step if step < STEPS else {STEPS: STEPS - 1, STEPS + 1: 5}.get(step, step - STEPS - 2)) * STEP_NS


def test_bad_inputs_are_logged_counted_skipped_and_sets_continue(capfd):
    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth
    from mvpose_ros.io.synthetic import load_motion
    from mvpose_ros.ros.convert import array_to_image, camera_to_camera_info
    from mvpose_ros.ros.heatmap_msgs import heatmaps_to_image
    from mvpose_ros.ros.markers import pose_array_to_numpy
    from mvpose_ros.ros.nodes.rpsm_node import RpsmNode
    from mvpose_ros.ros.nodes.sync_node import SyncNode
    from mvpose_ros.ros.sync import ns_to_stamp, stamp_ns

    rig, motion = load_shipped_rig("h36m_S9"), load_motion()
    small = [c.scaled(64 / c.width, 48 / c.height) for c in rig]
    grids = [heatmap_camera(c, 32, 24) for c in rig]
    did, context, checker, executor = open_free_domain("reliability_bad_input")
    sync = SyncNode(context=context, parameter_overrides=overrides(
        {"cameras": CAMS, "input_qos": "reliable", "slop": 0.01, "status_period": 0.1, "camera_timeout": 5.0}))
    rpsm = RpsmNode(context=context, parameter_overrides=overrides(
        {"cameras": CAMS, "rig_file": "h36m_S9", "method": "triangulation", "status_period": 0.1,
         "set_timeout": 0.3, "camera_timeout": 5.0}))
    for node in (sync, rpsm):
        executor.add_node(node)
    got = {"sets": [], "poses": {}, "sync": [], "rpsm": []}
    checker.create_subscription(String, "/sync/sets", lambda m: got["sets"].append(json.loads(m.data)), QOS)
    checker.create_subscription(PoseArray, "/human_pose_3d",
                                lambda m: got["poses"].setdefault(stamp_ns(m), []).append(pose_array_to_numpy(m)), QOS)
    checker.create_subscription(String, "/sync/status", lambda m: got["sync"].append(json.loads(m.data)), LATCHED)
    checker.create_subscription(String, "/human_pose_3d/status", lambda m: got["rpsm"].append(json.loads(m.data)),
                                LATCHED)
    cam_pubs = {c: (checker.create_publisher(Image, f"/{c}/image_raw", QOS),
                    checker.create_publisher(CameraInfo, f"/{c}/camera_info", QOS)) for c in CAMS}
    map_pubs = {c: (checker.create_publisher(Image, f"/{c}/heatmaps", QOS),
                    checker.create_publisher(CameraInfo, f"/{c}/heatmaps/camera_info", QOS)) for c in CAMS}
    report_pub = checker.create_publisher(String, "/heatmaps/sets", QOS)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not all(
                p.get_subscription_count() for pubs in (cam_pubs, map_pubs) for pair in pubs.values() for p in pair):
            executor.spin_once(timeout_sec=0.05)
        spin(executor, 0.3)
        pixels = np.zeros((48, 64, 3), np.uint8)
        for step in range(STEPS + 2 + LOOP):
            stamp = ns_to_stamp(stamp_of(step))
            sync_bad, rpsm_bad = SYNC_CASES.get(step, (None, None)), RPSM_CASES.get(step, (None, None))
            maps = render_ground_truth(motion.joints[(stamp_of(step) - 10**9) // STEP_NS * 5], grids, 2.0)
            for v, cam in enumerate(CAMS):
                image = array_to_image(pixels, "rgb8", small[v].frame_id, stamp)
                info = camera_to_camera_info(small[v], stamp)
                if sync_bad[0] == cam:
                    image, info = corrupt_image(image, sync_bad[1]), corrupt_info(info, sync_bad[1])
                cam_pubs[cam][0].publish(image)
                cam_pubs[cam][1].publish(info)
                view = maps[v]
                case = rpsm_bad[1] if rpsm_bad[0] == cam else None
                if case in ("nan", "inf"):
                    view = view.copy()
                    view[2, 5, 5] = np.nan if case == "nan" else np.inf
                heat = heatmaps_to_image(view[:16] if case == "joints" else view[:, :12, :16] if case == "shape"
                                         else view, grids[v].frame_id, stamp)
                if case == "encoding":
                    heat.encoding = "mono8"
                map_pubs[cam][0].publish(heat)
                map_pubs[cam][1].publish(corrupt_info(camera_to_camera_info(grids[v], stamp), case or ""))
            if rpsm_bad[1] == "report":
                report_pub.publish(String(data="{not json"))
            spin(executor, 0.35)
        spin(executor, 1.0)
    finally:
        executor.shutdown()
        for node in (sync, rpsm, checker):
            node.destroy_node()
        context.try_shutdown()
    log = capfd.readouterr().err

    # sync_node: every bad case counted on its camera, the node kept going, and the loop's sets came out
    status = got["sync"][-1]
    assert status["invalid"] == {c: sum(1 for cam, _ in SYNC_CASES.values() if cam == c) for c in CAMS}, status
    emitted = [(s["stamp_ns"], sorted(s["cameras"])) for s in got["sets"]]
    full = sorted(CAMS)
    expected = ([(stamp_of(0), full), (stamp_of(4), full[:3])] + [(stamp_of(s), full) for s in (5, 9)]
                + [(stamp_of(s), full) for s in range(STEPS + 2, STEPS + 2 + LOOP)])
    assert emitted == expected, (emitted, status)
    assert status["resets"] == 1 and status["sets_dropped"].get("time_jump", 0) == 0, status
    assert status["messages_dropped"]["cam_0"].get("duplicate", 0) + status["messages_dropped"]["cam_0"].get(
        "late", 0) >= 2, status
    assert status["sets_dropped"]["no_match"] >= 5, status
    for topic, text in [("/cam_0/camera_info", "field 'k' must be 9 finite values"),
                        ("/cam_1/camera_info", "field 'k' must be 9 finite values"),
                        ("/cam_2/camera_info", "field 'd' has 3 values; plumb_bob needs 5"),
                        ("/cam_3/image_raw", "image is 64x48 but its camera_info says 32x24"),
                        ("/cam_0/image_raw", "unsupported image encoding 'bogus'"),
                        ("/cam_1/image_raw", ""), ("/cam_2/camera_info", "CameraInfo has zero image size")]:
        assert f"{topic}: {text}" in log, (topic, text, log)

    # rpsm_node: bad views left out (3 views still give a pose), the bad report counted, duplicates late
    status = got["rpsm"][-1]
    per_cam = {c: sum(1 for cam, _ in RPSM_CASES.values() if cam == c) for c in CAMS}
    assert status["invalid"] == per_cam | {"heatmaps/sets": 1}, status
    first_round = [stamp_of(s) for s in range(STEPS)]
    assert sorted(got["poses"]) == first_round, (sorted(got["poses"]), status)
    loop = [stamp_of(s) for s in range(STEPS + 2, STEPS + 2 + LOOP)]
    assert [len(got["poses"][s]) for s in first_round] == [2 if s in loop else 1 for s in first_round]
    assert status["poses_out"] == STEPS + LOOP and status["sets_dropped"]["late"] == 16, status
    for k, s in enumerate(first_round):
        error = np.linalg.norm(got["poses"][s][0] - motion.joints[k * 5], axis=-1).mean()
        assert error < 0.05, (k, error)
    for text in ["/cam_0/heatmaps: heatmap holds NaN or Inf", "/cam_1/heatmaps: heatmap holds NaN or Inf",
                 "/cam_2/heatmaps: heatmap is 16x12 but its camera_info says 32x24",
                 "/cam_3/heatmaps: heatmap encoding '32FC16' is not 32FC17",
                 "/cam_0/heatmaps: heatmap encoding 'mono8' is not 32FC17",
                 "/cam_1/heatmaps/camera_info: field 'k' must be 9 finite values", "/heatmaps/sets: malformed set"]:
        assert text in log, (text, log)
