"""people_node fed by two 2D nodes, each serving half the cameras: a set goes on once both have reported.

The test plays two people_2d_node processes' part over real DDS to a real people_node process: per set,
node A's cameras (cam_0, cam_2) see nobody and report first; node B's (cam_1, cam_3) see two people and
report 0.15 s later. Were the first report taken as the whole set, nobody would ever be found; merged,
both people are tracked. In one set node B stays silent: that set still goes out (after set_timeout)
with node A's cameras, and the sets after it are whole again.
"""

import json

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from mvpose_ros.ros.qos import use_shm_profile  # noqa: E402

use_shm_profile()

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from ros_harness import RosDomain, stop  # noqa: E402
from std_msgs.msg import Int32MultiArray, String  # noqa: E402
from test_people_node import CAMS, people_2d_publishers, start_people_node, two_walks  # noqa: E402

GROUPS = (["cam_0", "cam_2"], ["cam_1", "cam_3"])


def test_people_node_merges_the_reports_of_two_2d_nodes(tmp_path):
    from mvpose_ros.core.people.simulated_detections import view_detections
    from mvpose_ros.ros.convert import camera_to_camera_info
    from mvpose_ros.ros.people_msgs import multiarray_stamp_ns, people_2d_message
    from mvpose_ros.ros.sync import ns_to_stamp

    rig, people = two_walks()
    ros = RosDomain("people_split")
    node = ros.node
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = {"ids": [], "status": []}
    node.create_subscription(Int32MultiArray, "/humans_3d/ids", lambda m: got["ids"].append(
        (multiarray_stamp_ns(m), sorted(m.data))), qos)
    node.create_subscription(String, "/humans_3d/status", lambda m: got["status"].append(json.loads(m.data)), latched)
    pubs = people_2d_publishers(node, qos)
    reports = node.create_publisher(String, "/people_2d/sets", qos)
    proc = start_people_node(ros, tmp_path / "people.log", 1.0)
    rng = np.random.default_rng(1)
    stamps = [3 * 10**9 + k * 10**8 for k in range(len(people))]
    silent = 5  # node B does not report this set

    def alive():
        assert proc.poll() is None, (tmp_path / "people.log").read_text()

    try:
        ros.spin_until(lambda: node.count_publishers("/humans_3d/ids") and all(  # start-up and discovery: slow
            p.get_subscription_count() for pair in pubs.values() for p in pair) and reports.get_subscription_count(),
            60, alive=alive)
        for k, ns in enumerate(stamps):
            stamp = ns_to_stamp(ns)
            found = view_detections(rig, people[k], rng, noise_px=1.0, missed_joint=0.0)
            for half, group in enumerate(GROUPS):
                if half == 1 and k == silent:
                    continue
                for cam in group:
                    v = CAMS.index(cam)
                    points, conf = (found.points[v], found.confidences[v]) if half else \
                        (np.zeros((0, 17, 2)), np.zeros((0, 17)))  # node A's cameras see nobody
                    pubs[cam][0].publish(people_2d_message(points, conf, stamp, rig[v].frame_id))
                    pubs[cam][1].publish(camera_to_camera_info(rig[v], stamp))
                reports.publish(String(data=json.dumps({"stamp_ns": ns, "cameras": group, "group": group})))
                ros.spin_for(0.15)
            if k == silent:
                ros.spin_for(1.5)  # the set timeout lets it go with node A's cameras
        ros.spin_until(lambda: got["status"] and got["status"][-1]["sets_out"] == len(stamps), 60)
    finally:
        stop(proc)
        ros.close()
    text = (tmp_path / "people.log").read_text()
    assert proc.returncode == 0, text
    assert [s for s, _ in got["ids"]] == stamps, text
    ids = [i for _, i in got["ids"]]
    assert ids[0] == [] and ids[1:silent] == [[0, 1]] * (silent - 1), ids  # seen only through node B's cameras
    assert ids[silent] == [], ids  # node B silent: node A's cameras alone, who see nobody
    assert ids[silent + 1:] == [[0, 1]] * (len(stamps) - silent - 1), ids  # ids kept over the gap
    assert got["status"][-1]["reports"]["merged"] == len(stamps) - 1
