"""The people graph over real DDS: people_2d_node -> people_node, in `mvpose run` and as separate processes,
on real two-person bags (rosbags); the people messages and their bad input."""

import importlib.util
import json

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy", reason="rclpy is not installed")

from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Int32MultiArray, String  # noqa: E402

from mvpose_ros.ros.qos import use_shm_profile  # noqa: E402

use_shm_profile()

from ros_harness import REPO, NodeProcesses, RosDomain, quiet_for  # noqa: E402
from test_graph_run import free_domain  # noqa: E402

from mvpose_ros.cli import main  # noqa: E402
from mvpose_ros.errors import MvposeError  # noqa: E402
from mvpose_ros.ros.people_msgs import (  # noqa: E402
    ids_message,
    multiarray_stamp_ns,
    people_2d_message,
    people_2d_to_numpy,
    people_markers,
    std_message,
)

CAMS = ["cam_0", "cam_1", "cam_2", "cam_3"]


def two_person_bag(path, frames):
    """The shipped walk and a second person (the same clip, placed apart), 10 fps, images scaled 0.25."""
    from mvpose_ros.io.synthetic import SyntheticScene, load_motion, place_people, resolve_rig, write_synthetic_bag

    rig = resolve_rig("h36m:S9")
    walk = load_motion()
    placed = place_people([walk, load_motion()], rig)
    scene = SyntheticScene(rig.scaled(0.25), walk, others=(placed[1],))
    write_synthetic_bag(path, scene, num_frames=frames, stride=5)


def keypoints_config(tmp_path, **people_2d):
    config = yaml.safe_load((REPO / "config" / "graph_keypoints.yaml").read_text())
    config["people_2d_node"]["ros__parameters"].update({"noise_px": 0.75} | people_2d)
    config["people_node"]["ros__parameters"]["threshold_px"] = 8.0  # 250 px images
    path = tmp_path / "people.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def triangulation_keypoints_config(tmp_path):
    """keypoints_config with people_node triangulating: for tests about the 2D stage. (path, its values)."""
    path = keypoints_config(tmp_path)
    values = yaml.safe_load(path.read_text())
    values["people_node"]["ros__parameters"]["method"] = "triangulation"
    path.write_text(yaml.safe_dump(values))
    return path, values


def replay_params(bag, rate: float, ground_truth: int = 1, rig: int = 2) -> list[str]:
    """replay_node's parameters: play ``bag`` once every camera topic and the latched topics have their readers."""
    waits = ",".join([f"/{c}/{t}" for c in CAMS for t in ("image_raw/compressed", "camera_info")]
                     + [f"/humans_3d/ground_truth={ground_truth}", f"/rig/calibration={rig}"])
    return ["-p", f"bag:={bag}", "-p", f"rate:={rate}", "-p", "start_delay:=0.2", "-p", f"wait_subscribers:={waits}"]


def test_people_2d_message_round_trip_and_bad_input():
    points = np.arange(2 * 17 * 2, dtype=float).reshape(2, 17, 2)
    points[1, 3] = np.nan
    conf = np.full((2, 17), 0.8)
    msg = people_2d_message(points, conf, ns_stamp(5), "cam_0_optical")
    got, got_conf = people_2d_to_numpy(msg, "/cam_0/people_2d", 17)
    assert np.array_equal(np.isnan(got), np.isnan(points)) and np.allclose(got[0], points[0])
    assert got_conf[1, 3] == 0.0 and np.allclose(got_conf[0], 0.8) and len(msg.poses) == 34
    empty = people_2d_to_numpy(people_2d_message(np.zeros((0, 17, 2)), np.zeros((0, 17)), ns_stamp(5), "c"), "t", 17)
    assert empty[0].shape == (0, 17, 2)
    last = msg.poses.pop()
    with pytest.raises(MvposeError, match="/cam_0/people_2d: 33 poses"):
        people_2d_to_numpy(msg, "/cam_0/people_2d", 17)
    msg.poses.append(last)
    msg.poses[0].position.z = 1.5
    with pytest.raises(MvposeError, match="confidence"):
        people_2d_to_numpy(msg, "/cam_0/people_2d", 17)


def test_humans_messages_carry_the_stamp_and_a_colour_and_label_per_id():
    ids = ids_message(np.array([4, 9]), 123)
    std = std_message(np.full((2, 17), 0.01), 123)
    assert list(ids.data) == [4, 9] and multiarray_stamp_ns(ids) == 123 == multiarray_stamp_ns(std)
    assert [d.size for d in std.layout.dim[:2]] == [2, 17]
    joints = np.stack([np.zeros((17, 3)), np.ones((17, 3))])
    markers = people_markers(np.array([4, 9]), joints, ns_stamp(123)).markers
    labels = [m.text for m in markers if m.text]
    assert labels == ["id 4", "id 9"] and {m.ns for m in markers[1:]} == {"person_4", "person_9"}
    colours = {m.ns: (m.color.r, m.color.g, m.color.b) for m in markers[1:]}
    assert colours["person_4"] != colours["person_9"]


def ns_stamp(ns):
    from mvpose_ros.ros.sync import ns_to_stamp

    return ns_to_stamp(ns)


def test_mvpose_run_scores_two_people_and_records_the_people_topics(tmp_path, monkeypatch, capsys):
    from rosbags.rosbag2 import Reader

    from mvpose_ros.io.bag_schema import typestore

    bag, record = tmp_path / "two", tmp_path / "out"
    two_person_bag(bag, 14)
    free_domain(monkeypatch, "people_run")
    assert main(["run", "--config", str(keypoints_config(tmp_path)), "--bag", str(bag), "--record", str(record),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames_in"] == 14 and summary["poses_out"] == 14 and summary["stages"][1] == "people_node"
    assert summary["persons_gt"] == 2 and summary["id_switches"] == 0 and summary["false_person_frames"] == 0
    assert summary["missed_person_frames"] <= 2 and max(summary["persons_mpjpe_mm"]) < 60.0
    assert summary["people"]["track_ids"] == [0, 1]
    with Reader(record) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        conn = next(c for c in reader.connections if c.topic == "/humans_3d/poses")
        poses = [typestore().deserialize_cdr(raw, conn.msgtype) for _, _, raw in reader.messages([conn])]
    assert counts["/humans_3d/ids"] == 14 and counts["/human_pose_3d"] == 14 and counts["/cam_2/people_2d"] == 14
    assert counts["/humans_3d/ground_truth"] == 14  # kept from the played bag
    assert [len(p.poses) for p in poses[1:]] == [34] * 13 and poses[0].header.frame_id == "world"


def test_people_nodes_as_processes_keep_ids_over_dds(tmp_path):
    """replay, sync, people_2d_node and people_node each in its own process; ids and poses stamped alike."""
    from mvpose_ros.ros.markers import pose_array_to_numpy
    from mvpose_ros.ros.sync import stamp_ns

    bag = tmp_path / "two"
    two_person_bag(bag, 12)
    config = keypoints_config(tmp_path)
    ros = RosDomain("people_procs")
    node = ros.node
    got = {"poses": {}, "ids": {}, "finished": False}
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(  # replay_node stays up after the bag: its latched status says when it has played
        String, "/replay/status", lambda m: got.update(finished=got["finished"] or json.loads(m.data)["finished"]),
        latched)
    node.create_subscription(PoseArray, "/humans_3d/poses",
                             lambda m: got["poses"].setdefault(stamp_ns(m), pose_array_to_numpy(m)), qos)
    node.create_subscription(Int32MultiArray, "/humans_3d/ids",
                             lambda m: got["ids"].setdefault(multiarray_stamp_ns(m), list(m.data)), qos)
    cams = ["-p", f"cameras:={json.dumps(CAMS)}"]
    specs = {"sync": ["sync_node", "--params-file", str(REPO / "config" / "graph.yaml"), *cams,
                      "-p", "input_qos:=reliable"],
             "people_2d": ["people_2d_node", "--params-file", str(config), *cams,
                           "-p", "ground_truth_topic:=/humans_3d/ground_truth"],
             "people": ["people_node", "--params-file", str(config), *cams]}
    procs = NodeProcesses(ros.env, tmp_path)
    try:
        for key, (module, *params) in specs.items():
            procs.start(key, module, params)
        ready = ("/cam_0/sync/camera_info", "/cam_0/people_2d", "/humans_3d/ids")
        # three node processes start and match: slow on a loaded host
        assert ros.spin_until(lambda: all(node.count_publishers(t) for t in ready), 90, alive=procs.alive), \
            procs.logs()
        procs.start("replay", "replay_node", replay_params(bag, 2.0))
        assert ros.spin_until(lambda: got["finished"], 90, alive=procs.alive), procs.logs()  # the bag played
        ros.spin_until(quiet_for(3.0, lambda: len(got["ids"])), 90)  # and no new ids for 3 s
    finally:
        procs.stop()
        ros.close()
    log = procs.logs()
    assert len(got["ids"]) == 12, log
    assert set(got["ids"]) == set(got["poses"])  # the companion ids share the PoseArray's stamps
    later = [got["ids"][s] for s in sorted(got["ids"])[1:]]
    assert all(sorted(ids) == [0, 1] for ids in later), later
    for stamp, ids in got["ids"].items():
        assert got["poses"][stamp].shape == (17 * len(ids), 3)
    first = {i: got["poses"][s].reshape(-1, 17, 3)[ids.index(i), 0] for s, ids in
             [(sorted(got["ids"])[1], later[0])] for i in (0, 1)}
    final = {i: got["poses"][s].reshape(-1, 17, 3)[ids.index(i), 0] for s, ids in
             [(sorted(got["ids"])[-1], later[-1])] for i in (0, 1)}
    for i in (0, 1):  # each id stays on its own person: the pelvis moves less than to the other person
        assert np.linalg.norm(final[i] - first[i]) < np.linalg.norm(final[i] - first[1 - i])


CLIP = REPO.parent / "shared" / "data" / "video" / "pose2sim_single"


def convert_real_clip(bag, frames: int, capsys) -> None:
    """Skip without the shared clip or the BlazePose models; else convert the clip's first ``frames`` into ``bag``."""
    if not CLIP.is_dir():
        pytest.skip(f"the real clip is not at {CLIP} (../shared missing)")
    if not all(importlib.util.find_spec(m) for m in ("mediapipe", "ai_edge_litert")):
        pytest.skip("mediapipe (holds the .tflite models) or ai-edge-litert is not installed: pip install .[blazepose]")
    assert main(["convert", "video", "--calibration", str(REPO / "mvpose_ros" / "data" / "rigs" /
                                                         "pose2sim_single.yaml"),
                 "--videos", *[str(CLIP / f"cam0{i}.mp4") for i in range(1, 5)], "--max-frames", str(frames),
                 "--out", str(bag), "--quiet"]) == 0
    capsys.readouterr()


def test_blazepose_multi_people_graph_on_the_real_clip(tmp_path, monkeypatch, capsys):
    """The real 4-camera clip (a performer and a bystander): BlazePose's own models per camera -> people_node."""
    from rosbags.rosbag2 import Reader

    from mvpose_ros.core.skeleton import H36M17
    from mvpose_ros.io.bag_schema import typestore

    bag, record = tmp_path / "clip", tmp_path / "out"
    convert_real_clip(bag, 8, capsys)
    free_domain(monkeypatch, "people_real_clip")
    config = yaml.safe_load((REPO / "config" / "graph_real_multi.yaml").read_text())
    # slow sets are waited for (as `mvpose demo` does for a network): BlazePose on a loaded host (CI) can take
    # more than the 2 s in flight, and this test is about the people graph, not its speed
    config.setdefault("replay_node", {}).setdefault("ros__parameters", {})["in_flight_timeout"] = 120.0
    (tmp_path / "graph.yaml").write_text(yaml.safe_dump(config))
    assert main(["run", "--config", str(tmp_path / "graph.yaml"), "--bag", str(bag), "--record",
                 str(record), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["poses_out"] == 8 and summary["people_2d_source"] == "blazepose_multi"
    assert set(summary["people"]["track_ids"]) <= {0, 1}  # a performer and a bystander: no third id
    with Reader(record) as reader:
        conns = {c.topic: c for c in reader.connections}
        ids = [list(typestore().deserialize_cdr(raw, conns["/humans_3d/ids"].msgtype).data)
               for _, _, raw in reader.messages([conns["/humans_3d/ids"]])]
        poses = [typestore().deserialize_cdr(raw, conns["/humans_3d/poses"].msgtype)
                 for _, _, raw in reader.messages([conns["/humans_3d/poses"]])]
    assert all(0 in i for i in ids[1:]), ids  # the performer: one id from the second set on
    performer = np.stack([np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses]).reshape(-1, 17, 3)
                          [i.index(0)] for msg, i in zip(poses[1:], ids[1:])])
    bones = H36M17.bone_lengths(performer)  # (F, E) m
    assert np.nanmedian(np.nanstd(bones, axis=0)) < 0.03 and 0.3 < np.nanmedian(bones.sum(axis=1)) < 8.0


def test_graph_yaml_people_sections_are_complete_and_choose_the_graph():
    from mvpose_ros.ros.graph import _flatten, node_overrides, people_graph
    from mvpose_ros.ros.params import load_params_file, validate_all
    from mvpose_ros.ros.people_params import PEOPLE_2D_PARAMS, PEOPLE_PARAMS

    graph = REPO / "config" / "graph.yaml"
    for node, specs in (("people_2d_node", PEOPLE_2D_PARAMS), ("people_node", PEOPLE_PARAMS)):
        values = _flatten(load_params_file(graph, node))
        assert set(values) == {s.name for s in specs}
        assert validate_all(specs, values, node) == {s.name: s.default for s in specs}  # documents the defaults
    assert not people_graph(graph)  # it holds fusion_node and rpsm_node too: the one-person graph
    assert people_graph(REPO / "config" / "graph_keypoints.yaml") and people_graph(REPO / "config" /
                                                                                   "graph_real_multi.yaml")
    with pytest.raises(MvposeError, match="people_node: parameter 'people_tracker.gate_m': expected float"):
        node_overrides(graph, "people_node", {"people_tracker.gate_m": "far"})
