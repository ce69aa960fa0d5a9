"""The people graph with its 2D stage split over two people_2d_node processes, as the launch file starts it
(`people_2d_processes:=2`): the node names and parameters of `graph_choice.people_2d_plan`, every node its
own process over real DDS (replay, sync, two 2D nodes, people_node) on a real two-person bag.

Each 2D process must serve its own camera group and people_node must merge their reports: were the plan's
groups wrong (both the same cameras, or a renamed node left without its section's parameters), the set
reports would not cover the cameras (``merged`` short of the sets) or the 2D nodes would not start.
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

FRAMES = 12


def test_the_launch_plans_two_2d_processes_serve_their_groups_and_people_node_merges_them(tmp_path):
    from mvpose_ros.ros.graph_choice import people_2d_plan
    from mvpose_ros.ros.people_msgs import multiarray_stamp_ns

    bag = tmp_path / "two"
    two_person_bag(bag, FRAMES)
    config, _ = triangulation_keypoints_config(tmp_path)  # this test is about the 2D split
    plan = people_2d_plan(config, 2)
    assert [name for name, _ in plan] == ["people_2d_node_0", "people_2d_node_1"]
    ros = RosDomain("people_2d_processes")
    node = ros.node
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = {"ids": {}, "people": None, "two_d": {}}
    node.create_subscription(Int32MultiArray, "/humans_3d/ids",
                             lambda m: got["ids"].setdefault(multiarray_stamp_ns(m), sorted(m.data)), qos)
    node.create_subscription(String, "/humans_3d/status", lambda m: got.update(people=json.loads(m.data)), latched)

    def two_d_status(msg):
        status = json.loads(msg.data)
        got["two_d"][tuple(status["cameras"])] = status["sets_out"]

    node.create_subscription(String, "/people_2d/status", two_d_status, latched)
    cams = ["-p", f"cameras:={json.dumps(CAMS)}"]
    procs = NodeProcesses(ros.env, tmp_path)
    try:
        procs.start("sync", "sync_node", ["--params-file", str(REPO / "config" / "graph.yaml"), *cams,
                                          "-p", "input_qos:=reliable"])
        for name, extra in plan:  # as the launch file passes them: the node renamed, its parameters given
            params = tmp_path / f"{name}.yaml"
            params.write_text(yaml.safe_dump({name: {"ros__parameters": extra | {"status_period": 0.2}}}))
            procs.start(name, "people_2d_node", ["-r", f"__node:={name}", "--params-file", str(params)])
        procs.start("people", "people_node", ["--params-file", str(config), *cams, "-p", "status_period:=0.2"])
        ready = ("/cam_0/sync/camera_info", "/cam_0/people_2d", "/cam_1/people_2d", "/humans_3d/ids")
        # four node processes start and match: slow on a loaded host
        assert ros.spin_until(lambda: all(node.count_publishers(t) for t in ready), 120, alive=procs.alive), \
            procs.logs()
        procs.start("replay", "replay_node", replay_params(bag, 2.0, ground_truth=2, rig=3))
        # the bag played through both 2D processes and people_node (replay_node itself stays up at the end)
        ros.spin_until(lambda: len(got["ids"]) == FRAMES and (got["people"] or {}).get("sets_out") == FRAMES
                       and sorted(got["two_d"].values()) == [FRAMES, FRAMES], 180, alive=procs.alive)
        ros.spin_until(quiet_for(2.0, lambda: len(got["ids"])), 30)
    finally:
        procs.stop()
        ros.close()
    logs = procs.logs()
    assert all(code == 0 for code in procs.returncodes().values()), (procs.returncodes(), logs)
    assert got["two_d"] == {("cam_0", "cam_2"): FRAMES, ("cam_1", "cam_3"): FRAMES}, (got["two_d"], logs)
    reports = got["people"]["reports"]
    assert reports["merged"] == FRAMES and reports["overflowed"] == 0, (got["people"], logs)
    assert len(got["ids"]) == FRAMES, logs
    later = [got["ids"][s] for s in sorted(got["ids"])[1:]]
    assert all(ids == [0, 1] for ids in later), later  # both people, each seen through both processes' cameras
