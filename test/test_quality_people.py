"""`mvpose quality` per person: a real recording of the people graph (two people, `keypoints` source, DDS),
each track judged against its own detections; the core matching on arrays; recordings that lack something."""

import json
import math
import re

import numpy as np
import pytest
import yaml

from mvpose_ros.cli import main
from mvpose_ros.core.evaluation.people_quality import (
    assess_people,
    assess_person,
    match_view,
    mirror_index,
    person_evidence,
)
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.pose_bag import write_pose_bag
from mvpose_ros.io.synthetic import (
    SyntheticScene,
    load_motion,
    place_people,
    resolve_rig,
    write_synthetic_bag,
)

FRAMES = 14


@pytest.fixture(scope="module")
def rig():
    return resolve_rig("h36m:S9")


@pytest.fixture(scope="module")
def two_people(rig):
    """Two real H36M poses 2 m apart (F, P=2, J, 3) m and their exact projections (F, V, P, J, 2) px."""
    walk = load_motion("builtin")
    placed = place_people([walk, load_motion("builtin")], rig)
    poses = np.stack([placed[0].joints[:20:2], placed[1].joints[5:25:2]], axis=1)
    return poses, np.moveaxis(rig.project(poses), 0, 1)


def _views(points, order, drop=()):
    """Per view the people in ``order[v]`` (shuffled identities), full confidence; ``drop``: views sending nothing."""
    return [None if v in drop else (points[v][order[v]], np.ones(points[v].shape[:2])[order[v]])
            for v in range(len(points))]


# ---------------------------------------------------------------- core, on arrays


def test_each_person_is_matched_to_their_own_detections_in_shuffled_views(rig, two_people):
    poses, points = two_people
    order = [[1, 0], [0, 1], [1, 0], [0, 1]]
    ids = [np.array([7, 3])] * len(poses)
    sets = [_views(points[f], order, drop=(2,) if f == 0 else ()) for f in range(len(poses))]
    report = assess_people(ids, list(poses), sets, rig, joints=None)
    assert [p["track"] for p in report["persons"]] == [3, 7] and report["persons_per_frame_median"] == 2.0
    assert set(report["unmatched_detections_per_view"].values()) == {0}
    for person in report["persons"]:
        assert person["frames"] == len(poses)
        assert person["reprojection_px_median"] < 1e-6 and person["loo_px_median"] < 1e-3
        assert all(v < 1e-6 for v in person["reprojection_px_median_per_view"].values())
        assert person["bone_length_std_mm_median"] < 1e-3  # the same skeleton in every frame
        assert list(person["matched_frames_per_view"].values()) == [len(poses), len(poses), len(poses) - 1,
                                                                    len(poses)]
    # the index of each person's detection in a shuffled view
    index, swapped = match_view(poses[0], points[0, 1][[1, 0]], np.ones((2, 17)), rig[1], 50.0, 0.5)
    assert index.tolist() == [1, 0] and not swapped.any()


def test_a_left_right_swapped_detection_is_still_the_persons_and_counts_as_error(rig, two_people):
    poses, points = two_people
    flipped = points.copy()
    flipped[3:6, 1, 0] = points[3:6, 1, 0][:, mirror_index()]  # view 1 swaps person 0's sides in sets 3-5
    ids = [np.array([0, 1])] * len(poses)
    report = assess_people(ids, list(poses), [_views(flipped[f], [[1, 0]] * 4) for f in range(len(poses))], rig,
                           joints=None)
    person = report["persons"][0]
    assert person["matched_frames_per_view"][rig[1].name] == len(poses)  # not left out
    assert person["left_right_swapped_per_view"][rig[1].name] == 3 and report["persons"][1][
        "left_right_swapped_per_view"] == {cam.name: 0 for cam in rig}
    assert set(report["unmatched_detections_per_view"].values()) == {0}
    one = assess_people(ids[:4], list(poses[:4]), [_views(flipped[f], [[1, 0]] * 4) for f in range(3, 7)], rig,
                        joints=None)["persons"][0]
    assert one["reprojection_px_median_per_view"][rig[1].name] > 10.0  # 3 of 4 sets swapped: their error shows
    assert mirror_index()[H36M17.index("l_wrist")] == H36M17.index("r_wrist") and mirror_index()[0] == 0


def test_a_person_judged_against_the_other_persons_detections_scores_large(rig, two_people):
    poses, points = two_people
    right = assess_person(poses[:, 0], points[:, :, 0], np.ones(points.shape[:2] + (17,)), rig, joints=None)
    wrong = assess_person(poses[:, 0], points[:, :, 1], np.ones(points.shape[:2] + (17,)), rig, joints=None)
    assert right["reprojection_px_median"] < 1e-6 and wrong["reprojection_px_median"] > 100.0


def test_a_person_far_from_every_detection_is_unmatched_not_mixed_in(rig, two_people):
    poses, points = two_people
    moved = poses.copy()
    moved[:, 1] += np.array([0.0, 0.0, 0.6])  # person 1's estimate 0.6 m too high in every set
    ids = [np.array([0, 1])] * len(poses)
    report = assess_people(ids, list(moved), [_views(points[f], [[0, 1]] * 4) for f in range(len(poses))], rig,
                           gate_fraction=0.05)
    good, bad = report["persons"]
    assert good["reprojection_px_median"] < 1e-6 and sum(good["matched_frames_per_view"].values()) == 4 * len(poses)
    assert list(report["unmatched_detections_per_view"].values()) == [len(poses)] * 4  # person 1's own, left
    # no detection of their own, and none borrowed from person 0: no figure (NaN), not a small one
    assert sum(bad["matched_frames_per_view"].values()) == 0 and math.isnan(bad["reprojection_px_median"])
    wide = assess_people(ids, list(moved), [_views(points[f], [[0, 1]] * 4) for f in range(len(poses))], rig,
                         gate_fraction=1.0)["persons"][1]
    assert wide["reprojection_px_median"] > 30.0  # a wide gate takes their own (distant) detection: large error


def _taken(order, people=2):
    """The recorded association of ``_views(points, order)``: (P, V) index of each person's detection per view."""
    return np.array([[list(o).index(p) for o in order] for p in range(people)])


def test_a_recorded_association_is_taken_as_recorded_not_matched_again(rig, two_people):
    poses, points = two_people
    order = [[1, 0], [0, 1], [1, 0], [0, 1]]
    ids = [np.array([0, 1])] * len(poses)
    sets = [_views(points[f], order) for f in range(len(poses))]
    moved = poses.copy()
    moved[:, 1] += np.array([0.0, 0.0, 0.6])  # person 1 placed 0.6 m too high: beyond the 5 % gate everywhere
    right = [_taken(order)] * len(poses)
    report = assess_people(ids, list(moved), sets, rig, joints=None, gate_fraction=0.05, taken=right)
    good, bad = report["persons"]
    assert report["people_association_sets"] == {"recorded": len(poses), "reprojection": 0}
    assert good["reprojection_px_median"] < 1e-6
    # the detections they took, under no gate: their error shows (matching again would leave them unmatched, NaN)
    assert sum(bad["matched_frames_per_view"].values()) == 4 * len(poses) and bad["reprojection_px_median"] > 30.0
    assert set(report["unmatched_detections_per_view"].values()) == {0}
    # a wrong record (every person given the other's detection) is followed too: both score large
    wrong = [_taken(order)[::-1]] * len(poses)
    crossed = assess_people(ids, list(poses), sets, rig, joints=None, taken=wrong)["persons"]
    assert all(p["reprojection_px_median"] > 100.0 for p in crossed)
    # sets without a record (None) fall back to matching; a person who took nothing in a view is not seen there
    partial = [None] * 3 + [np.where(np.arange(4) == 2, -1, _taken(order))] * (len(poses) - 3)
    mixed = assess_people(ids, list(poses), sets, rig, joints=None, taken=partial)
    assert mixed["people_association_sets"] == {"recorded": len(poses) - 3, "reprojection": 3}
    assert all(p["reprojection_px_median"] < 1e-6 for p in mixed["persons"])
    assert [p["matched_frames_per_view"][rig[2].name] for p in mixed["persons"]] == [3, 3]
    assert list(mixed["unmatched_detections_per_view"].values()) == [0, 0, 2 * (len(poses) - 3), 0]
    with pytest.raises(MvposeError, match=r"set 0 view 1: recorded detections \[2, 0\] for 2 people and 2"):
        person_evidence(ids[:1], [poses[0]], sets[:1], rig, taken=[np.array([[1, 2, 1, 0], [0, 0, 0, 1]])])
    with pytest.raises(MvposeError, match=r"set 0: recorded detections of shape \(2, 3\) for 2 people and 4 views"):
        person_evidence(ids[:1], [poses[0]], sets[:1], rig, taken=[np.zeros((2, 3))])
    with pytest.raises(MvposeError, match="1 sets of recorded detections for 2 sets"):
        person_evidence(ids[:2], list(poses[:2]), sets[:2], rig, taken=[None])


def test_runs_keep_the_tracks_of_a_restarted_tracker_apart(rig, two_people):
    poses, points = two_people
    pelvis = poses[:, 1, :1]
    smaller = poses.copy()
    smaller[:, 1] = pelvis + 0.8 * (poses[:, 1] - pelvis)  # person 1 a fifth smaller: other bone lengths
    uv = np.moveaxis(rig.project(smaller), 0, 1)
    F = len(poses)
    # the tracker started again half-way (a looping bag): ids from 0 again, now person 1 took id 0
    ids = [np.array([0, 1])] * (F // 2) + [np.array([1, 0])] * (F - F // 2)
    runs = [0] * (F // 2) + [1] * (F - F // 2)
    sets = [_views(uv[f], [[0, 1]] * 4) for f in range(F)]
    apart = assess_people(ids, list(smaller), sets, rig, joints=None, runs=runs)
    assert [(p["run"], p["track"], p["frames"]) for p in apart["persons"]] == [
        (0, 0, F // 2), (0, 1, F // 2), (1, 0, F - F // 2), (1, 1, F - F // 2)]
    assert apart["people_runs"] == 2 and all(p["bone_length_std_mm_median"] < 1e-3 for p in apart["persons"])
    merged = assess_people(ids, list(smaller), sets, rig, joints=None)  # no runs: one id, two people
    assert [(p["run"], p["frames"]) for p in merged["persons"]] == [(0, F), (0, F)] and merged["people_runs"] == 1
    assert all(p["bone_length_std_mm_median"] > 10.0 for p in merged["persons"])


def test_bad_shapes_and_gates_raise(rig, two_people):
    poses, points = two_people
    with pytest.raises(MvposeError, match="set 0: 1 ids"):
        person_evidence([np.array([0])], [poses[0]], [_views(points[0], [[0, 1]] * 4)], rig)
    with pytest.raises(MvposeError, match="2D people of 3 views"):
        person_evidence([np.array([0, 1])], [poses[0]], [_views(points[0], [[0, 1]] * 4)[:3]], rig)
    with pytest.raises(MvposeError, match="view 1: 2D people of shape"):
        views = _views(points[0], [[0, 1]] * 4)
        views[1] = (views[1][0][:, :5], views[1][1][:, :5])
        person_evidence([np.array([0, 1])], [poses[0]], [views], rig)
    with pytest.raises(MvposeError, match="2 sets of ids, 1 of poses"):
        person_evidence([np.array([0, 1])] * 2, [poses[0]], [_views(points[0], [[0, 1]] * 4)], rig)
    with pytest.raises(MvposeError, match="match gate"):
        person_evidence([], [], [], rig, gate_fraction=0.0)


# ---------------------------------------------------------------- a real recording of the people graph


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """The people graph (`mvpose run`, DDS) on a synthetic two-person bag, recorded."""
    pytest.importorskip("rclpy", reason="rclpy is not installed")
    from test_sync_node import REPO, open_free_domain

    from mvpose_ros.ros.qos import use_shm_profile

    use_shm_profile()
    root = tmp_path_factory.mktemp("people_quality")
    rig = resolve_rig("h36m:S9")
    walk = load_motion()
    placed = place_people([walk, load_motion()], rig)
    write_synthetic_bag(root / "two", SyntheticScene(rig.scaled(0.25), walk, others=(placed[1],)),
                        num_frames=FRAMES, stride=5)
    config = yaml.safe_load((REPO / "config" / "graph_keypoints.yaml").read_text())
    config["people_2d_node"]["ros__parameters"]["noise_px"] = 0.75
    config["people_node"]["ros__parameters"]["threshold_px"] = 8.0  # 250 px images
    (root / "people.yaml").write_text(yaml.safe_dump(config))
    did, context, node, executor = open_free_domain("quality_people")
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ROS_DOMAIN_ID", str(did))
        assert main(["run", "--config", str(root / "people.yaml"), "--bag", str(root / "two"), "--record",
                     str(root / "rec")]) == 0
    return root


def _quality(args, capsys) -> dict:
    capsys.readouterr()
    assert main(["quality", *map(str, args), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_recorded_people_each_fit_their_own_detections(recording, capsys):
    report = _quality([recording / "rec"], capsys)
    assert report["persons_unavailable"] is None and report["persons_per_frame_median"] == 2.0
    # left: the detections of the sets before an id is confirmed (tentative people are not published)
    assert all(n <= 4 for n in report["unmatched_detections_per_view"].values())
    persons = report["persons"]
    assert [p["track"] for p in persons] == [0, 1]
    for person in persons:
        assert FRAMES - 2 <= person["frames"] <= FRAMES  # the first set is before an id is confirmed
        assert set(person) >= {"reprojection_px_median", "reprojection_px_median_per_view",
                               "bone_length_std_mm_median", "loo_px_median"}
        # 0.75 px detector noise on 250 px images: each person fits their own detections within a few px
        assert person["reprojection_px_median"] < 3.0 and person["loo_px_median"] < 4.0
        assert len(person["reprojection_px_median_per_view"]) == 4
        assert all(v < 3.0 for v in person["reprojection_px_median_per_view"].values())
        assert all(n >= person["frames"] - 1 for n in person["matched_frames_per_view"].values())
        assert person["bone_length_std_mm_median"] < 20.0
    # the single-person keys stay; /human_pose_3d (the longest-tracked) is judged against its own detections
    assert report["detections"] == "people_2d" and report["frames"] == FRAMES and report["views"] == 4
    assert report["reprojection_px_median"] < 3.0 and "loo_px_median" in report and "pose_rate" in report


def test_recorded_track_against_the_other_tracks_detections_is_large(recording):
    from mvpose_ros.io.evidence import load_rig_from_bags
    from mvpose_ros.io.people_evidence import read_people_evidence

    rig = load_rig_from_bags([recording / "rec"], None)
    people = read_people_evidence(recording / "rec", len(rig), 17)
    tracks = person_evidence(people["ids"], people["poses"], people["people_2d"], rig)
    own, other = tracks[0], tracks[1]
    common, a, b = np.intersect1d(own["frames"], other["frames"], return_indices=True)
    assert len(common) >= FRAMES - 2
    right = assess_person(own["poses"][a], own["points"][a], own["confidence"][a], rig)
    swapped = assess_person(own["poses"][a], other["points"][b], other["confidence"][b], rig)
    assert right["reprojection_px_median"] < 3.0
    assert swapped["reprojection_px_median"] > 20.0 * right["reprojection_px_median"]
    assert swapped["reprojection_px_median"] > 15.0  # 30 px here: the two people on 250 px images


def test_the_recorded_association_is_the_graphs_and_quality_uses_it(recording, tmp_path, capsys):
    from mvpose_ros.io.evidence import load_rig_from_bags
    from mvpose_ros.io.people_evidence import read_people_evidence

    rig = load_rig_from_bags([recording / "rec"], None)
    people = read_people_evidence(recording / "rec", len(rig), 17)
    assert all(t is not None for t in people["taken"]) and len(people["taken"]) == FRAMES
    agree = taken = 0
    for set_ids, set_poses, views, record in zip(people["ids"], people["poses"], people["people_2d"], people["taken"]):
        assert record.shape == (len(set_ids), 4)
        for v, (points, conf) in enumerate(views):
            index, _ = match_view(set_poses, points, conf, rig[v], 0.1 * max(rig[v].width, rig[v].height), 0.5)
            taken += int((record[:, v] >= 0).sum())
            agree += int(((record[:, v] == index) & (index >= 0)).sum())
    # the graph's own association: on this clean scene each person took the detection nearest their reprojection
    assert taken >= 4 * 2 * (FRAMES - 2) and agree == taken
    report = _quality([recording / "rec"], capsys)
    assert report["people_association_sets"] == {"recorded": FRAMES, "reprojection": 0} and report["people_runs"] == 1

    def crossed(topic, msg):  # every person given the other person's detections
        if topic == "/humans_3d/detections" and len(msg.data) == 8:
            msg.data = np.asarray(msg.data, dtype=np.int32).reshape(2, 4)[::-1].ravel()

    _copy_without(recording / "rec", tmp_path / "crossed", r"^$", crossed)
    wrong = _quality([tmp_path / "crossed"], capsys)
    assert all(p["reprojection_px_median"] > 15.0 for p in wrong["persons"])  # followed, so the error shows
    _copy_without(recording / "rec", tmp_path / "old", r"^/humans_3d/detections$")  # as recorded before it existed
    old = _quality([tmp_path / "old"], capsys)
    assert old["people_association_sets"] == {"recorded": 0, "reprojection": FRAMES}
    assert all(p["reprojection_px_median"] < 3.0 for p in old["persons"])


def test_quality_text_lists_each_track(recording, capsys):
    capsys.readouterr()
    assert main(["quality", str(recording / "rec")]) == 0
    out = capsys.readouterr().out
    assert "2D from people_2d" in out and re.search(r"track 0 +1[234] sets", out) and "track 1" in out
    assert f"association recorded in {FRAMES} sets, matched in 0" in out and "runs" not in out
    assert main(["quality", str(recording / "rec"), "--people-gate", "0"]) == 2


def test_out_draws_each_person_over_the_played_images(recording, tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["quality", str(recording / "rec"), "--input", str(recording / "two"), "--out", str(out)]) == 0
    capsys.readouterr()
    people = sorted(p.name for p in out.glob("people_f*.png"))
    assert len(people) == 3 * 4 and len(list(out.glob("overlay_f*.png"))) == 3 * 4  # 3 sets x 4 cameras
    assert set(json.loads((out / "quality.json").read_text())["figures"]) >= set(people)
    assert main(["quality", str(recording / "rec"), "--out", str(tmp_path / "none")]) == 0  # no images: none
    assert not list((tmp_path / "none").glob("*.png"))


def _copy_without(src, dst, drop: str, change=None):
    """The recording ``src`` rewritten to ``dst`` without the topics matching ``drop``; ``change(topic, msg)``
    may alter each message (in place).
    """
    from rosbags.rosbag2 import Reader, Writer

    from mvpose_ros.io.bag_schema import typestore

    ts = typestore()
    with Reader(src) as reader, Writer(dst, version=Writer.VERSION_LATEST) as writer:
        conns = {}
        for c in reader.connections:
            if not re.match(drop, c.topic):
                conns[c.id] = writer.add_connection(c.topic, c.msgtype, typestore=None, msgdef=c.msgdef.data,
                                                    rihs01=c.digest, offered_qos_profiles=c.ext.offered_qos_profiles)
        for c, stamp, raw in reader.messages([c for c in reader.connections if c.id in conns]):
            if change is not None:
                msg = ts.deserialize_cdr(raw, c.msgtype)
                change(c.topic, msg)
                raw = ts.serialize_cdr(msg, c.msgtype)
            writer.write(conns[c.id], stamp, raw)


def test_malformed_people_messages_name_their_topic(recording, tmp_path):
    def bad_confidence(topic, msg):
        if topic == "/cam_1/people_2d" and msg.poses:
            msg.poses[0].position.z = 1.5

    def short_ids(topic, msg):
        if topic == "/humans_3d/ids" and len(msg.data) == 2:
            msg.data = msg.data[:1]

    _copy_without(recording / "rec", tmp_path / "conf", r"^$", bad_confidence)
    assert main(["quality", str(tmp_path / "conf")]) == 2
    from mvpose_ros.io.recorded_quality import assess_recording

    with pytest.raises(MvposeError, match=r"topic /cam_1/people_2d at stamp \d+ ns: a joint confidence"):
        assess_recording(tmp_path / "conf")
    _copy_without(recording / "rec", tmp_path / "ids", r"^$", short_ids)
    with pytest.raises(MvposeError, match=r"topic /humans_3d/ids at stamp \d+ ns: 1 ids for 2 people"):
        assess_recording(tmp_path / "ids")

    def far_block(topic, msg):
        if topic == "/humans_3d/detections" and len(msg.data) == 8:
            data = np.array(msg.data, dtype=np.int32)
            data[5] = 7  # person 1 took block 7 of cam_1's two people
            msg.data = data

    def no_cameras(topic, msg):
        if topic == "/humans_3d/detections":
            msg.layout.dim[1].label = "people_again"

    _copy_without(recording / "rec", tmp_path / "far", r"^$", far_block)
    with pytest.raises(MvposeError, match=r"topic /humans_3d/detections at stamp \d+ ns: a person took block 7 of "
                                          r"/cam_1/people_2d, which holds 2 people"):
        assess_recording(tmp_path / "far")
    _copy_without(recording / "rec", tmp_path / "label", r"^$", no_cameras)
    assert main(["quality", str(tmp_path / "label")]) == 2
    with pytest.raises(MvposeError, match=r"topic /humans_3d/detections at stamp \d+ ns: layout.dim\[1\] is not"):
        assess_recording(tmp_path / "label")


def test_a_recording_without_people_2d_says_so(recording, tmp_path, capsys):
    _copy_without(recording / "rec", tmp_path / "no2d", r"^/cam_\d+/people_2d$")
    report = _quality([tmp_path / "no2d"], capsys)
    assert report["persons"] is None and "people_2d" in report["persons_unavailable"]
    assert report["detections"] == "bag"  # auto falls back to the 2D ground truth of the synthetic bag
    with pytest.raises(MvposeError, match="--detections people_2d"):
        from mvpose_ros.io.recorded_quality import assess_recording

        assess_recording(tmp_path / "no2d", detections="people_2d")
    _copy_without(recording / "rec", tmp_path / "noids", r"^/humans_3d/ids$")
    assert "/humans_3d/ids" in _quality([tmp_path / "noids"], capsys)["persons_unavailable"]


def test_a_one_person_recording_has_no_persons(rig, tmp_path, capsys):
    motion = load_motion("builtin")
    scene = SyntheticScene(rig.scaled(0.25), motion)
    write_synthetic_bag(tmp_path / "dataset", scene, num_frames=4, stride=5)
    idx = scene.frame_indices(4, 5)
    write_pose_bag(tmp_path / "recorded", None, np.asarray([scene.stamp_ns(int(i)) for i in idx]),
                   motion.joints[idx])
    report = _quality([tmp_path / "recorded", "--input", tmp_path / "dataset"], capsys)
    assert report["detections"] == "bag" and report["reprojection_px_median"] < 1e-3
    assert report["persons"] is None and "/humans_3d/poses" in report["persons_unavailable"]
