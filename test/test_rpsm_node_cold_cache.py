"""rpsm_node with an empty numba cache, over real DDS: it answers sets (numpy path) while a child process compiles
the kernels, then loads them from the cache the child filled and switches; every set is answered, and every pose
equals this process's numpy reference path (same messages, same limb tracker) within 1e-9 m.
"""

import json
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")
pytest.importorskip("numba", reason="numba is not installed")

from mvpose_ros.ros.qos import use_shm_profile  # noqa: E402

use_shm_profile()  # this process's participants use the graph's transports too (before any context exists)

from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from ros_harness import REPO, RosDomain, start_node, stop  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402

CAMS = ["cam_0", "cam_1", "cam_2", "cam_3"]
AFTER_SWITCH = 4  # sets sent once the status says the kernels serve
MAX_SETS = 2000  # a bound on the loop only (a cold compile here is ~100 sets at this pace)


def _reference(params: dict):
    """The node's estimate on its numpy path, in this process: (maps, infos) of one set -> joints (J, 3)."""
    from mvpose_ros.core.pose3d.estimate import estimate_pose_std
    from mvpose_ros.core.pose3d.limb_online import LimbTracker
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors
    from mvpose_ros.ros.convert import camera_info_to_camera
    from mvpose_ros.ros.graph_params import RPSM_PARAMS, rpsm_config
    from mvpose_ros.ros.heatmap_msgs import image_to_heatmaps
    from mvpose_ros.ros.params import load_params_file, validate_all
    from mvpose_ros.ros.rig_source import load_rig_spec

    values = validate_all(RPSM_PARAMS, load_params_file(REPO / "config" / "graph.yaml", "rpsm_node") | params)
    config = replace(rpsm_config(values), compiled=False)
    rig = load_rig_spec(values["rig_file"])
    priors = LimbPriors.default()
    tracker = LimbTracker(priors)

    def estimate(images, infos):
        cams = [camera_info_to_camera(info, next(c for c in rig if c.frame_id == info.header.frame_id))
                for info in infos]
        maps = np.stack([image_to_heatmaps(m, "ref", 17, (i.width, i.height)) for m, i in zip(images, infos)])
        return estimate_pose_std(maps, cams, values["method"], config, priors, tracker=tracker).joints

    return estimate


def test_rpsm_node_answers_sets_while_a_child_compiles_its_kernels(tmp_path):
    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth
    from mvpose_ros.io.synthetic import load_motion
    from mvpose_ros.ros.convert import camera_to_camera_info
    from mvpose_ros.ros.heatmap_msgs import heatmaps_to_image
    from mvpose_ros.ros.markers import pose_array_to_numpy
    from mvpose_ros.ros.sync import ns_to_stamp, stamp_ns

    rig = load_shipped_rig("h36m_S9")
    grids = [heatmap_camera(c, 64, 48) for c in rig]
    motion = load_motion()
    ros = RosDomain("rpsm_cold_cache")
    node = ros.node
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = {"poses": {}, "status": []}
    node.create_subscription(PoseArray, "/human_pose_3d", lambda m: got["poses"].setdefault(stamp_ns(m), m), qos)
    node.create_subscription(String, "/human_pose_3d/status", lambda m: got["status"].append(json.loads(m.data)),
                             latched)
    pubs = {c: (node.create_publisher(Image, f"/{c}/heatmaps", qos),
                node.create_publisher(CameraInfo, f"/{c}/heatmaps/camera_info", qos)) for c in CAMS}
    cache = tmp_path / "numba_cache"
    cache.mkdir()
    env = dict(ros.env, NUMBA_CACHE_DIR=str(cache))  # empty: nothing of the kernels is cached
    params = ["--params-file", str(REPO / "config" / "graph.yaml"), "-p", "rig_file:=h36m_S9",
              "-p", "status_period:=0.1", "-p", "set_timeout:=0.3"]
    log = tmp_path / "rpsm.log"
    proc = start_node("rpsm_node", params, env, log)
    sent: list[tuple[int, list, list]] = []

    def alive():
        assert proc.poll() is None, log.read_text()

    def state():
        return got["status"][-1]["kernels"]["state"] if got["status"] else None

    try:
        assert ros.spin_until(lambda: node.count_publishers("/human_pose_3d") and all(
            p.get_subscription_count() for pair in pubs.values() for p in pair), 240, alive=alive), log.read_text()
        switched_at = None
        for k in range(MAX_SETS):
            stamp_value = 10**9 + k * 10**8
            stamp = ns_to_stamp(stamp_value)
            maps = render_ground_truth(motion.joints[(5 * k) % len(motion.joints)], grids, 2.0)
            images = [heatmaps_to_image(maps[v], grids[v].frame_id, stamp) for v in range(len(CAMS))]
            infos = [camera_to_camera_info(grids[v], stamp) for v in range(len(CAMS))]
            for v, cam in enumerate(CAMS):
                pubs[cam][0].publish(images[v])
                pubs[cam][1].publish(infos[v])
            sent.append((stamp_value, images, infos))
            assert ros.spin_until(lambda s=stamp_value: s in got["poses"], 120, alive=alive), (k, log.read_text())
            ros.spin_for(0.05)  # the next status
            if switched_at is None and state() in ("compiled", "failed"):
                switched_at = k
            if switched_at is not None and k >= switched_at + AFTER_SWITCH:
                break
        ros.spin_until(lambda: got["status"] and got["status"][-1]["poses_out"] == len(sent), 60)
    finally:
        stop(proc)
        ros.close()
    text = log.read_text()
    assert proc.returncode == 0, text
    assert "not in numba's cache: compiling them in process" in text, text
    # answered before the kernels were ready: a status counted poses while the child still compiled
    assert any(s["kernels"]["state"] == "compiling" and s["poses_out"] >= 1 for s in got["status"]), got["status"]
    last = got["status"][-1]
    kernels = last["kernels"]
    assert kernels["state"] == "compiled", (kernels, text)
    assert kernels["switch_s"] is not None and kernels["hits"] > 0 and kernels["misses"] == 0, kernels  # loaded
    assert last["poses_out"] == len(sent) and last["sets_dropped"] == {} and last["dropped"] == {}, last
    assert sorted(got["poses"]) == [s for s, _, _ in sent]
    reference = _reference({"rig_file": "h36m_S9"})
    for stamp_value, images, infos in sent:  # in the node's order: the limb tracker follows the same sets
        np.testing.assert_allclose(pose_array_to_numpy(got["poses"][stamp_value]), reference(images, infos),
                                   rtol=0, atol=1e-9, err_msg=str(stamp_value))
    assert any(p.name.endswith(".nbi") for p in cache.rglob("*")), "the child filled the cache"
