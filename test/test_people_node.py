"""people_node as a real process over real DDS: per-camera 2D people in, tracked 3D people out; bad input.

The test publishes what people_2d_node would (each view's people of two real walks seen by the real H36M
S9 rig, shuffled, 1 px noise), with one malformed message, one set where nobody is seen, and a second run
of the same stamps (a bag played again). The outputs are recorded too (``BagRecorder``): ``/humans_3d/detections``
names, per published person, the detection of that person in every camera, and quality per person keeps the
two runs' tracks apart.
"""

import json

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from mvpose_ros.ros.qos import use_shm_profile  # noqa: E402

use_shm_profile()

from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from ros_harness import RosDomain, exit_of_bad_parameter, start_node, stop  # noqa: E402
from sensor_msgs.msg import CameraInfo  # noqa: E402
from std_msgs.msg import Float32MultiArray, Int32MultiArray, String  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

CAMS = ["cam_0", "cam_1", "cam_2", "cam_3"]


def two_walks():
    """The H36M S9 rig and two real walks on crossing paths: (rig, (8, 2, J, 3) world joints)."""
    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.core.people.simulated_detections import on_path
    from mvpose_ros.io.synthetic import load_motion

    clip = load_motion().joints
    return load_shipped_rig("h36m_S9"), np.stack([on_path(clip[0:40:5], (-0.6, -0.5), (-0.6, 0.5)),
                                                  on_path(clip[200:240:5], (0.6, 0.5), (0.6, -0.5))], axis=1)


def people_2d_publishers(node, qos) -> dict:
    """What people_2d_node publishes per camera: {camera: (people_2d, its camera_info) publishers}."""
    return {c: (node.create_publisher(PoseArray, f"/{c}/people_2d", qos),
                node.create_publisher(CameraInfo, f"/{c}/people_2d/camera_info", qos)) for c in CAMS}


def start_people_node(ros, log, set_timeout: float):
    """people_node as a process on ``ros``'s domain: the S9 rig, triangulation, status every 0.1 s."""
    return start_node("people_node", ["-p", "rig_file:=h36m_S9", "-p", "status_period:=0.1",
                                      "-p", f"set_timeout:={set_timeout}", "-p", "method:=triangulation"], ros.env, log)


def test_people_node_tracks_two_people_and_survives_bad_and_empty_sets(tmp_path):
    from mvpose_ros.core.people.simulated_detections import view_detections
    from mvpose_ros.io.people_evidence import read_detections
    from mvpose_ros.ros.convert import camera_to_camera_info
    from mvpose_ros.ros.markers import pose_array_to_numpy
    from mvpose_ros.ros.people_msgs import multiarray_stamp_ns, people_2d_message
    from mvpose_ros.ros.recorder import BagRecorder
    from mvpose_ros.ros.sync import ns_to_stamp, stamp_ns

    rig, people = two_walks()
    ros = RosDomain("people_node")
    node = ros.node
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = {"poses": [], "ids": [], "std": [], "one": [], "markers": [], "status": []}
    node.create_subscription(PoseArray, "/humans_3d/poses", lambda m: got["poses"].append(
        (stamp_ns(m), pose_array_to_numpy(m))), qos)
    node.create_subscription(Int32MultiArray, "/humans_3d/ids", lambda m: got["ids"].append(
        (multiarray_stamp_ns(m), list(m.data))), qos)
    node.create_subscription(Float32MultiArray, "/humans_3d/std", lambda m: got["std"].append(np.array(m.data)), qos)
    node.create_subscription(PoseArray, "/human_pose_3d", lambda m: got["one"].append(pose_array_to_numpy(m)), qos)
    node.create_subscription(MarkerArray, "/humans_3d/markers", lambda m: got["markers"].append(m), qos)
    node.create_subscription(String, "/humans_3d/status", lambda m: got["status"].append(json.loads(m.data)), latched)
    node.create_subscription(Int32MultiArray, "/humans_3d/detections", lambda m: got["taken"].append(
        read_detections(m, "/humans_3d/detections")), qos)
    got["taken"] = []
    pubs = people_2d_publishers(node, qos)
    recorder = BagRecorder(tmp_path / "rec", [(t, k, qos) for t, k in RECORDED] + [
        (f"/{c}/people_2d", "geometry_msgs/msg/PoseArray", qos) for c in CAMS if c != "cam_1"],  # its bad message
        context=ros.context)
    ros.executor.add_node(recorder)
    proc = start_people_node(ros, tmp_path / "people.log", 0.3)
    rng = np.random.default_rng(0)
    sent = []  # what each set's views saw, with the true person of each detection
    start = 3 * 10**9
    plan = [(start + k * 10**8, people[k]) for k in range(8)]
    plan[4] = (plan[4][0], people[4, :0])  # nobody seen
    plan += [(10**9 + k * 10**8, people[k]) for k in range(3)]  # stamps 2 s back: the bag played again

    def alive():
        assert proc.poll() is None, (tmp_path / "people.log").read_text()

    try:  # start-up and discovery: slow on a loaded host
        assert ros.spin_until(lambda: node.count_publishers("/humans_3d/ids") and all(
            p.get_subscription_count() for pair in pubs.values() for p in pair), 60, alive=alive), \
            (tmp_path / "people.log").read_text()
        for k, (ns, persons) in enumerate(plan):
            stamp = ns_to_stamp(ns)
            found = view_detections(rig, persons, rng, noise_px=1.0, missed_joint=0.0)
            sent.append(found)
            for v, cam in enumerate(CAMS):
                msg = people_2d_message(found.points[v], found.confidences[v], stamp, rig[v].frame_id)
                if k == 2 and cam == "cam_1":
                    msg.poses.pop()  # not a whole number of people: this camera is left out of the set
                pubs[cam][0].publish(msg)
                pubs[cam][1].publish(camera_to_camera_info(rig[v], stamp))
            ros.spin_for(0.2)
        ros.spin_until(lambda: got["status"] and got["status"][-1]["sets_out"] == len(plan) and all(
            recorder.counts[t] == len(plan) for t, _ in RECORDED), 60)  # and every output recorded
    finally:
        stop(proc)
        recorder.close()
        ros.close()
    text = (tmp_path / "people.log").read_text()
    assert proc.returncode == 0, text
    assert len(got["ids"]) == len(plan) and [s for s, _ in got["ids"]] == [s for s, _ in got["poses"]], text
    ids = [sorted(i) for _, i in got["ids"]]
    assert ids[0] == [] and ids[1:4] == [[0, 1]] * 3  # the first set: tentative, not published
    assert ids[4] == [] and got["poses"][4][1].shape == (0, 3)  # nobody seen
    assert np.isnan(got["one"][4]).all() and np.isfinite(got["one"][3]).all()  # /human_pose_3d: NaN for nobody
    assert ids[5:8] == [[0, 1]] * 3  # a set with nobody does not lose the ids
    assert ids[8] == [] and ids[9:] == [[0, 1]] * 2  # played again: new tracks, ids from 0
    for (stamp, order), (_, poses) in zip(got["ids"][1:4], got["poses"][1:4]):
        k = (stamp - start) // 10**8
        blocks = poses.reshape(-1, 17, 3)
        truth = people[k]
        err = [np.linalg.norm(blocks[j] - truth, axis=-1).mean(axis=-1).min() for j in range(len(order))]
        assert max(err) < 0.05, err
    assert got["std"][2].shape == (34,) and np.isfinite(got["std"][2]).all()
    status = got["status"][-1]
    assert status["invalid"] == {"cam_0": 0, "cam_1": 1, "cam_2": 0, "cam_3": 0} and status["restarts"] == 1
    assert "/cam_1/people_2d: 33 poses is not a whole number" in text
    # the association: every published person took one true person's detections, in at least two cameras
    assert [s for s, _, _ in got["taken"]] == [s for s, _ in got["ids"]]
    for k, ((_, cameras, taken), (_, order)) in enumerate(zip(got["taken"], got["ids"])):
        assert cameras == CAMS and taken.shape == (len(order), 4)
        truth = [{int(sent[k].truth[v][i]) for v, i in enumerate(row) if i >= 0} for row in taken]
        assert all(len(t) == 1 for t in truth) and (taken >= 0).sum(axis=1).min(initial=2) >= 2, (k, taken)
        assert len({t.pop() for t in truth}) == len(order)  # two people, two true persons
        if k == 2:
            assert (taken[:, 1] == -1).all()  # cam_1's malformed message: left out of that set
    _quality_keeps_the_runs_apart(tmp_path / "rec", ids)


RECORDED = (("/humans_3d/poses", "geometry_msgs/msg/PoseArray"), ("/humans_3d/ids", "std_msgs/msg/Int32MultiArray"),
            ("/humans_3d/detections", "std_msgs/msg/Int32MultiArray"),
            ("/human_pose_3d", "geometry_msgs/msg/PoseArray"))


def _quality_keeps_the_runs_apart(record, ids):
    """Quality per person on the recording: the played-again stamps are a second run with tracks of their own."""
    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.core.evaluation.people_quality import assess_people
    from mvpose_ros.io.people_evidence import read_people_evidence

    rig = load_shipped_rig("h36m_S9")
    people = read_people_evidence(record, len(rig), 17)
    assert people["missing"] is None and people["views_2d"] == [0, 2, 3]
    assert people["runs"].tolist() == [0] * 8 + [1] * 3  # the same stamps twice: 11 sets, not 8
    report = assess_people(people["ids"], people["poses"], people["people_2d"], rig, taken=people["taken"],
                           runs=people["runs"])
    assert report["people_runs"] == 2 and report["people_association_sets"] == {"recorded": 11, "reprojection": 0}
    runs = [(p["run"], p["track"], p["frames"]) for p in report["persons"]]
    first = sum(1 for i in ids[:8] if 0 in i)
    assert runs == [(0, 0, first), (0, 1, first), (1, 0, 2), (1, 1, 2)], runs  # not one track 0 of first + 2 sets
    assert all(p["reprojection_px_median"] < 5.0 for p in report["persons"])


@pytest.mark.parametrize("module,param,message", [
    ("people_node", "people_filter.method:=magic", "people_filter: 'method' must be one of"),
    ("people_node", "people_tracker.min_hits:=0", "tracker parameter 'min_hits' must be an integer >= 1"),
    ("people_2d_node", "source:=magic", "people_2d_node: parameter 'source': 'magic' is not one of"),
])
def test_people_nodes_exit_2_naming_a_bad_parameter(module, param, message):
    result = exit_of_bad_parameter(module, param)
    assert result.returncode == 2 and message in result.stderr, result.stderr


def test_detections_message_round_trip_and_bad_layouts():
    from mvpose_ros.errors import MvposeError
    from mvpose_ros.io.people_evidence import read_detections
    from mvpose_ros.ros.people_msgs import detections_message, multiarray_stamp_ns

    taken = np.array([[0, -1, 2, 1], [1, 0, -1, 0]])
    msg = detections_message(taken, CAMS, 42)
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [
        ("people", 2, 8), ("cameras=cam_0,cam_1,cam_2,cam_3", 4, 4), ("stamp_ns=42", 1, 1)]
    stamp, cameras, back = read_detections(msg, "/humans_3d/detections")
    assert stamp == 42 == multiarray_stamp_ns(msg) and cameras == CAMS and np.array_equal(back, taken)
    nobody = read_detections(detections_message(np.zeros((0, 4)), CAMS, 7), "t")
    assert nobody[2].shape == (0, 4)
    with pytest.raises(MvposeError, match="hold a ','"):
        detections_message(taken, ["a,b", "c", "d", "e"], 1)
    msg.data = msg.data[:7]
    with pytest.raises(MvposeError, match="/humans_3d/detections at stamp 42 ns: 7 entries for 4 cameras"):
        read_detections(msg, "/humans_3d/detections")
