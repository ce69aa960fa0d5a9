"""sync_node's outputs: SyncPublishers over real DDS in one process, and the sync/status JSON."""

import json
import time

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_sync_node import open_free_domain  # noqa: E402

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.ros.convert import array_to_image, camera_to_camera_info, image_to_array  # noqa: E402
from mvpose_ros.ros.image_cdr import parse_image  # noqa: E402
from mvpose_ros.ros.sync import SyncPublishers, SyncSet, ns_to_stamp, set_report, stamp_ns, sync_status  # noqa: E402

CAMS = ("cam_0", "cam_1", "cam_2")
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def test_status_adds_cameras_invalid_and_size_drops_only_when_some():
    stats = {"sets_emitted": 3, "sets_dropped": {"no_match": 1}}
    status = sync_status(stats, CAMS, {"cam_0": 2}, 0)
    assert status == stats | {"cameras": list(CAMS), "invalid": {"cam_0": 2}}
    assert sync_status(stats, CAMS, {}, 4)["sets_dropped"] == {"no_match": 1, "size_mismatch": 4}
    assert stats["sets_dropped"] == {"no_match": 1}  # the synchronizer's own counters are left alone


def test_a_set_goes_out_under_its_shared_stamp_with_its_report():
    rig = load_shipped_rig("h36m_S9")
    did, context, node, executor = open_free_domain("sync_outputs")
    try:
        pubs = SyncPublishers(node, CAMS, QOS)
        got = {"image": [], "info": [], "sets": []}
        node.create_subscription(Image, "cam_0/sync/image_raw", got["image"].append, QOS)
        node.create_subscription(CameraInfo, "cam_0/sync/camera_info", got["info"].append, QOS)
        node.create_subscription(String, "sync/sets", lambda m: got["sets"].append(json.loads(m.data)), QOS)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not (pubs.per_camera["cam_0"][0].get_subscription_count()
                                                   and pubs.per_camera["cam_0"][1].get_subscription_count()
                                                   and pubs.sets.get_subscription_count()):
            executor.spin_once(timeout_sec=0.02)
        assert pubs.per_camera["cam_1"][0].get_subscription_count() == 0
        pixels = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
        items = []
        for k, capture in enumerate((1_000_000_005, 1_000_000_000)):
            image = array_to_image(pixels, "rgb8", f"cam_{k}_optical", ns_to_stamp(capture))
            items.append((parse_image(serialize_message(image), f"/cam_{k}/image_raw"),
                          camera_to_camera_info(rig[k], ns_to_stamp(capture))))
        sync_set = SyncSet(1_000_000_000, (1_000_000_005, 1_000_000_000, None), (*items, None))
        before = time.time_ns()
        pubs.publish(sync_set)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not (got["image"] and got["info"] and got["sets"]):
            executor.spin_once(timeout_sec=0.02)
        assert [stamp_ns(m) for m in got["image"]] == [1_000_000_000]
        assert got["image"][0].header.frame_id == "cam_0_optical"
        np.testing.assert_array_equal(image_to_array(got["image"][0]), pixels)
        assert [stamp_ns(m) for m in got["info"]] == [1_000_000_000] and got["info"][0].width == rig[0].width
        published = [report.pop("published_ns") for report in got["sets"]]  # its wall clock (2D queue delays)
        assert got["sets"] == [set_report(sync_set, CAMS)] and got["sets"][0]["missing"] == ["cam_2"]
        assert before <= published[0] <= time.time_ns()
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
