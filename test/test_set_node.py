"""SetNode over real DDS in one process: parts, reports and globals assembled by stamp, held until the rig is known."""

import json
import time

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CameraInfo  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_sync_node import open_free_domain  # noqa: E402

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.calibration.rig_yaml import rig_yaml_text  # noqa: E402
from mvpose_ros.ros.camera_cache import CameraCache  # noqa: E402
from mvpose_ros.ros.convert import camera_to_camera_info  # noqa: E402
from mvpose_ros.ros.graph_params import CAMERAS_PARAM, RIG_PARAM  # noqa: E402
from mvpose_ros.ros.params import ParamSpec  # noqa: E402
from mvpose_ros.ros.set_node import SetNode  # noqa: E402
from mvpose_ros.ros.sync import ns_to_stamp  # noqa: E402

CAMS = ["cam_0", "cam_1", "cam_2"]
SPECS = (CAMERAS_PARAM, RIG_PARAM, ParamSpec("set_timeout", "float", 5.0, "s", 0.001, 60.0),
         ParamSpec("camera_timeout", "float", 30.0, "s", 0.001, 3600.0))
QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


class Collector(SetNode):
    """Sets of camera infos (+ a 'gt' global: a PoseArray's frame_id) and the usable views of each."""

    def __init__(self, **kwargs) -> None:
        super().__init__("set_collector", SPECS, **kwargs)
        self.assemble(("info",), ("gt",), 1)
        self.cache = CameraCache()
        self.got = []
        for cam in self.cameras:
            self.subscribe_part(CameraInfo, cam, "info", f"{cam}/camera_info", QOS)
        self.subscribe_reports("sets", QOS)
        self.subscribe_global(PoseArray, "gt", "gt", lambda msg: msg.header.frame_id, QOS)

    def on_set(self, entry) -> None:
        self.got.append((entry.stamp_ns, [v.cam for v in self.views(entry, self.cache)], entry.globals["gt"]))


def tagged(stamp: int, tag: str) -> PoseArray:
    msg = PoseArray()
    msg.header.stamp, msg.header.frame_id = ns_to_stamp(stamp), tag
    return msg


def spin_until(executor, done, seconds=10.0):
    deadline = time.monotonic() + seconds
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return done()


def test_sets_wait_for_their_report_parts_and_rig_and_bad_inputs_are_counted():
    rig = load_shipped_rig("h36m_S9")
    did, context, driver, executor = open_free_domain("set_node")
    node = Collector(context=context, parameter_overrides=[Parameter("cameras", value=CAMS)])
    executor.add_node(node)
    try:
        assert node.topics == {cam: {"info": f"/{cam}/camera_info"} for cam in CAMS}
        infos = {cam: driver.create_publisher(CameraInfo, f"{cam}/camera_info", QOS) for cam in CAMS}
        sets, gt = driver.create_publisher(String, "sets", QOS), driver.create_publisher(PoseArray, "gt", QOS)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        rig_pub = driver.create_publisher(String, "/rig/calibration", latched)
        assert spin_until(executor, lambda: all(p.get_subscription_count() for p in infos.values())
                          and sets.get_subscription_count() and gt.get_subscription_count())
        for stamp in (10, 20):
            sets.publish(String(data=json.dumps({"stamp_ns": stamp, "cameras": ["cam_0", "cam_2"]})))
            for cam, camera in zip(["cam_0", "cam_2"], (rig[0], rig[2])):
                infos[cam].publish(camera_to_camera_info(camera, ns_to_stamp(stamp)))
            gt.publish(tagged(stamp, f"gt {stamp}"))
        bad = camera_to_camera_info(rig[1], ns_to_stamp(30))
        bad.k = [0.0] * 9
        infos["cam_1"].publish(bad)
        sets.publish(String(data="{not json"))
        assert spin_until(executor, lambda: node.invalid.get("cam_1") and node.invalid.get("sets"))
        assert node.sets.emitted == 2 and node.got == []  # complete, but held back: no rig yet
        unknown = camera_to_camera_info(rig[1], ns_to_stamp(40))
        unknown.header.frame_id = "nobody_optical"
        sets.publish(String(data=json.dumps({"stamp_ns": 40, "cameras": ["cam_0", "cam_1"]})))
        infos["cam_0"].publish(camera_to_camera_info(rig[0], ns_to_stamp(40)))
        infos["cam_1"].publish(unknown)
        gt.publish(tagged(40, "gt 40"))
        assert spin_until(executor, lambda: node.sets.emitted == 3)
        rig_pub.publish(String(data=rig_yaml_text(rig)))
        assert spin_until(executor, lambda: node.rig.rig is not None and len(node.got) == 3)
        assert node.got == [(10, ["cam_0", "cam_2"], "gt 10"), (20, ["cam_0", "cam_2"], "gt 20"),
                            (40, ["cam_0"], "gt 40")]
        assert node.invalid == {"cam_0": 0, "cam_1": 2, "cam_2": 0, "sets": 1}
    finally:
        executor.shutdown()
        node.destroy_node()
        driver.destroy_node()
        context.try_shutdown()
