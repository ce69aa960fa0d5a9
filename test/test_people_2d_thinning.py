"""Under overload the two people_2d_node processes drop the same sets (``max_queue_delay``, ros.set_thinning).

Every node its own process over real DDS (replay, sync, two 2D nodes, people_node) on a two-person bag.
Node 0 is told it is behind on every set (``max_queue_delay`` 1 ns, ``max_queued_sets`` 0: it raises
its thinning level as it would under a real overload), node 1 never is (100 s). Were each node to drop
on its own, node 1 would answer every set and node 0 only some: people_node would get half sets. With
the shared rule node 1 drops what node 0 drops (it hears node 0's level in its set reports), and
people_node drops the sets nobody answered at once instead of holding the newer ones back for
``set_timeout``.
"""

import json

import pytest
import yaml

pytest.importorskip("rclpy", reason="rclpy is not installed")

from mvpose_ros.ros.qos import use_shm_profile  # noqa: E402

use_shm_profile()

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from ros_harness import REPO, NodeProcesses, RosDomain, quiet_for  # noqa: E402
from std_msgs.msg import Int32MultiArray, String  # noqa: E402
from test_people_graph import CAMS, replay_params, triangulation_keypoints_config, two_person_bag  # noqa: E402

FRAMES = 50  # 5 s at 10 fps: the level rises at most once a second
GROUPS = (["cam_0", "cam_2"], ["cam_1", "cam_3"])
DELAYS = (1e-9, 100.0)


def test_two_2d_nodes_drop_the_same_sets_and_people_node_goes_on(tmp_path):
    from mvpose_ros.ros.people_msgs import multiarray_stamp_ns

    bag = tmp_path / "two"
    two_person_bag(bag, FRAMES)
    config, values = triangulation_keypoints_config(tmp_path)  # this test is about the 2D stage
    two_d = values["people_2d_node"]["ros__parameters"]
    ros = RosDomain("people_2d_thinning")
    node = ros.node
    qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = {"ids": {}, "people": None, "reports": {}}
    node.create_subscription(Int32MultiArray, "/humans_3d/ids",
                             lambda m: got["ids"].setdefault(multiarray_stamp_ns(m), sorted(m.data)), qos)
    node.create_subscription(String, "/humans_3d/status", lambda m: got.update(people=json.loads(m.data)), latched)

    def on_report(msg):
        report = json.loads(msg.data)
        got["reports"].setdefault(report["stamp_ns"], {})[report["group"][0]] = report.get("skipped", False)

    node.create_subscription(String, "/people_2d/sets", on_report, qos)
    cams = ["-p", f"cameras:={json.dumps(CAMS)}"]
    procs = NodeProcesses(ros.env, tmp_path)
    try:
        procs.start("sync", "sync_node", ["--params-file", str(REPO / "config" / "graph.yaml"), *cams,
                                          "-p", "input_qos:=reliable"])
        for k, (group, delay) in enumerate(zip(GROUPS, DELAYS)):
            name = f"people_2d_node_{k}"
            params = tmp_path / f"{name}.yaml"
            params.write_text(yaml.safe_dump({name: {"ros__parameters": two_d | {
                "cameras": group, "max_queue_delay": delay, "max_queued_sets": 0.0, "status_period": 0.2}}}))
            procs.start(name, "people_2d_node", ["-r", f"__node:={name}", "--params-file", str(params)])
        procs.start("people", "people_node", ["--params-file", str(config), *cams, "-p", "status_period:=0.2"])
        ready = ("/cam_0/sync/camera_info", "/cam_0/people_2d", "/cam_1/people_2d", "/humans_3d/ids")
        # five node processes start and match: slow on a loaded host
        assert ros.spin_until(lambda: all(node.count_publishers(t) for t in ready) and
                              node.count_subscribers("/people_2d/sets") >= 3, 120, alive=procs.alive), procs.logs()
        procs.start("replay", "replay_node", replay_params(bag, 1.0, ground_truth=2, rig=3))
        # replay_node stays up after the bag: wait for every set's two reports instead of its exit
        ros.spin_until(lambda: sum(len(r) == 2 for r in got["reports"].values()) == FRAMES, 210, alive=procs.alive)
        ros.spin_until(quiet_for(2.0, lambda: len(got["ids"])), 30)
    finally:
        procs.stop()
        ros.close()
    logs = procs.logs()
    assert all(code == 0 for code in procs.returncodes().values()), (procs.returncodes(), logs)
    reports = got["reports"]
    assert sum(len(r) == 2 for r in reports.values()) == FRAMES, (reports, logs)
    skipped = [s for s, r in reports.items() if r["cam_0"]]
    differ = [s for s, r in reports.items() if r["cam_0"] != r["cam_1"]]
    assert len(skipped) >= 3, reports  # node 0 thinned
    assert len(differ) <= max(1, len(skipped) // 10), (differ, reports)  # node 1 dropped the same sets
    answered = [s for s, r in reports.items() if not r["cam_0"] and not r["cam_1"]]
    assert set(answered) <= set(got["ids"]) and len(got["ids"]) <= FRAMES - len(skipped) + len(differ), logs
    dropped = got["people"]["dropped"]
    assert dropped.get("no_cameras_reported", 0) >= len(skipped) - len(differ), (got["people"], logs)
