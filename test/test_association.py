"""Several people: cross-view association never mixes persons; tracks keep identities over time."""

from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.core.people.association import Person, associate
from mvpose_ros.core.people.tracking import Tracker, TrackerConfig, track_persons
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import load_motion, resolve_rig

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture(scope="module")
def rig():
    return resolve_rig("h36m:S9")  # the real Human3.6M cameras


@pytest.fixture(scope="module")
def two_people():
    """(F, 2, J, 3) metres: two real mocap motions side by side (shared S1 posing if present, else builtin)."""
    walk = load_motion("builtin").joints[:60:3]
    other_path = SHARED / "data" / "mocap" / "h36m_S1_posing_1.npz"
    if other_path.exists():
        other = load_motion(other_path).joints[:60:3]
        other = other - other[:1, :1] + walk[:1, :1]  # start at the walker's place ...
    else:
        other = load_motion("builtin").joints[200:260:3]
    other = other + np.array([0.9, 0.6, 0.0])  # ... then stand ~1 m beside them
    return np.stack([walk, other], axis=1)


def _views(rig, people, rng, noise_px=1.5):
    """Per-view detections of every person in a random order, with pixel noise; and the orders used."""
    uv = rig.project(people)  # (V, P, J, 2)
    dets, confs, orders = [], [], []
    for v in range(len(rig)):
        order = rng.permutation(people.shape[0])
        dets.append(uv[v, order] + rng.normal(0, noise_px, uv[v, order].shape))
        confs.append(np.ones((len(order), uv.shape[2])))
        orders.append(order)
    return dets, confs, orders


def test_association_never_mixes_people(rig, two_people):
    rng = np.random.default_rng(7)
    for frame in two_people:
        dets, confs, orders = _views(rig, frame, rng)
        persons = associate(dets, confs, rig)
        assert len(persons) == 2
        for person in persons:
            truth = {int(orders[v][i]) for v, i in enumerate(person.views) if i >= 0}
            assert len(truth) == 1 and all(i >= 0 for i in person.views)  # one person, from all 4 views
            err = np.linalg.norm(person.joints - frame[truth.pop()], axis=-1)
            assert np.median(err) < 0.02


def test_inconsistent_view_is_rejected(rig, two_people):
    rng = np.random.default_rng(8)
    frame = two_people[5]
    dets, confs, orders = _views(rig, frame, rng)
    wrong = int(np.flatnonzero(orders[2] == 0)[0])
    dets[2][wrong] = dets[2][wrong] + rng.uniform(80, 150, size=dets[2][wrong].shape)  # a garbage detection
    persons = associate(dets, confs, rig)
    by_truth = {}
    for person in persons:
        truth = {int(orders[v][i]) for v, i in enumerate(person.views) if i >= 0}
        assert len(truth) == 1
        by_truth[truth.pop()] = person
    assert by_truth[0].views[2] == -1 and sum(i >= 0 for i in by_truth[0].views) == 3
    assert np.median(np.linalg.norm(by_truth[0].joints - frame[0], axis=-1)) < 0.02
    assert all(i >= 0 for i in by_truth[1].views)


def test_tracker_keeps_identities_over_time(rig, two_people):
    rng = np.random.default_rng(9)
    tracker = Tracker(TrackerConfig(gate_m=0.5, min_hits=1))
    identity = {}
    for k, frame in enumerate(two_people):
        dets, confs, orders = _views(rig, frame, rng)
        for person in track_persons(tracker, k * 3 / 50, associate(dets, confs, rig)):
            truth = int(orders[0][person.views[0]])
            identity.setdefault(person.track, truth)
            assert identity[person.track] == truth
    assert sorted(identity.values()) == [0, 1]


def test_one_view_person_and_errors(rig, two_people):
    frame = two_people[0]
    uv = rig.project(frame)  # (V, P, J, 2)
    dets = [uv[0][:1], uv[1][:1], np.zeros((0, 17, 2)), np.zeros((0, 17, 2))]
    confs = [np.ones((1, 17)), np.ones((1, 17)), np.zeros((0, 17)), np.zeros((0, 17))]
    persons = associate(dets, confs, rig)
    assert len(persons) == 1 and persons[0].views == (0, 0, -1, -1)
    assert associate([d[:0] for d in dets], [c[:0] for c in confs], rig) == []
    with pytest.raises(MvposeError, match="one .* per view"):
        associate(dets[:3], confs[:3], rig)
    tracker = Tracker(TrackerConfig(min_hits=1))
    first = track_persons(tracker, 0.0, [Person((0, 0, -1, -1), frame[0], 1.0)])
    far = track_persons(tracker, 0.04, [Person((0, 0, -1, -1), frame[0] + 2.0, 1.0)])  # jumped 3.5 m: new
    assert first[0].track != far[0].track


def test_tracker_many_people_and_a_missed_frame(two_people):
    rng = np.random.default_rng(11)
    base = two_people[0, 0]
    offsets = np.array([[1.2 * i, 0.0, 0.0] for i in range(8)])  # 8 people: one 16 x 16 assignment
    tracker = Tracker(TrackerConfig(gate_m=0.4, max_unseen_s=0.08, min_hits=1))
    ids = None
    for step in range(4):
        order = rng.permutation(8)
        drift = np.array([0.05 * step, 0.02 * step, 0.0])
        people = [Person((0,), base + offsets[i] + drift, 1.0) for i in order]
        if step == 2:
            people = people[1:]  # one person unseen for a frame keeps their track
            order = order[1:]
        tracks = {int(i): p.track for i, p in zip(order, track_persons(tracker, step * 0.04, people))}
        ids = tracks if ids is None else ids
        assert all(ids[i] == t for i, t in tracks.items())


# --- several people through the real H36M cameras (pairwise affinities, bounded cost) -------------------------

from mvpose_ros.core.geometry.camera import CameraRig  # noqa: E402
from mvpose_ros.core.people.association import pair_distances_px  # noqa: E402
from mvpose_ros.core.people.simulated_detections import (  # noqa: E402
    on_path,
    resample_motion,
    turned_rig,
    view_detections,
)

MOCAP = ("h36m_S11_walking_1", "cmu_131_01", "h36m_S1_posing_1", "bandai_dataset-2_wave-right-hand_normal_001",
         "h36m_S11_sitting_1", "bandai_dataset-1_kick_normal_001")


@pytest.fixture(scope="module")
def six_motions(shared_dir):
    """Six real clips of the shared mocap at 25 Hz, 2 s each."""
    motions = [load_motion(shared_dir / "data" / "mocap" / f"{name}.npz") for name in MOCAP]
    return [resample_motion(m.joints, m.fps, 25.0, 2.0) for m in motions]


def _ring(motions, count, radius=1.6):
    """(F, count, J, 3): the clips walking in place, standing apart on a ring around the capture area."""
    angles = np.arange(count) / count * 2 * np.pi
    spots = [(0.1 + radius * np.cos(a), 0.4 + radius * np.sin(a)) for a in angles]
    return np.stack([on_path(m, s, s) for m, s in zip(motions, spots)], axis=1)


def _check_frame(persons, dets, people_frame, max_median_m):
    """No person mixes true people or takes a spurious detection; returns which true people were found."""
    found = []
    for person in persons:
        who = {int(dets.truth[v][i]) for v, i in enumerate(person.views) if i >= 0}
        assert len(who) == 1, f"a person mixes detections of {who}"
        truth = who.pop()
        if truth < 0:  # only spurious detections agreeing by chance: not anyone
            continue
        found.append(truth)
        assert np.nanmedian(np.linalg.norm(person.joints - people_frame[truth], axis=-1)) < max_median_m
    assert len(found) == len(set(found)), "a true person split into two"
    return found


def _associate_frames(rig, people, seed, step, max_median_m):
    """(true people found, spurious-only persons, frames, most views of a person) over every ``step``-th frame."""
    rng = np.random.default_rng(seed)
    found = ghosts = most_views = 0
    frames = range(0, len(people), step)
    for f in frames:
        dets = view_detections(rig, people[f], rng, noise_px=3.0, missed_joint=0.05, spurious=0.5)
        persons = associate(dets.points, dets.confidences, rig)
        hits = _check_frame(persons, dets, people[f], max_median_m)
        found += len(hits)
        ghosts += len(persons) - len(hits)
        most_views = max([most_views] + [sum(i >= 0 for i in p.views) for p in persons])
    return found, ghosts, len(frames), most_views


@pytest.mark.parametrize("count", [2, 4, 6])
def test_several_people_with_noise_misses_and_spurious(rig, six_motions, count):
    found, ghosts, frames, _ = _associate_frames(rig, _ring(six_motions, count), count, 2, 0.03)
    assert found >= 0.97 * frames * count
    assert ghosts <= 0.35 * frames  # two views agreeing by chance; the tracker's confirmation keeps them out


def test_six_people_eight_cameras(rig, six_motions):
    rig8 = CameraRig(tuple(rig) + tuple(turned_rig(rig, np.pi / 4, (0.1, 0.4))))
    found, ghosts, frames, most_views = _associate_frames(rig8, _ring(six_motions, 6), 3, 5, 0.02)
    assert found >= 0.97 * frames * 6 and ghosts <= 0.2 * frames
    assert most_views >= 6  # people are seen in most of the 8 views


def test_detection_near_a_person_that_fits_nobody_is_left_out(rig, two_people):
    rng = np.random.default_rng(12)
    frame = two_people[3]
    dets, confs, orders = _views(rig, frame, rng)
    near = dets[1][int(np.flatnonzero(orders[1] == 0)[0])] + np.array([45.0, -30.0])  # 54 px off person 0
    dets[1] = np.concatenate([dets[1], near[None]])
    confs[1] = np.concatenate([confs[1], np.ones((1, frame.shape[1]))])
    persons = associate(dets, confs, rig)
    assert len(persons) == 2
    for person in persons:
        assert person.views[1] != len(dets[1]) - 1
        assert len({int(orders[v][i]) for v, i in enumerate(person.views) if i >= 0}) == 1


def test_person_out_of_two_views_still_associated(rig, six_motions):
    people = _ring(six_motions, 3)
    rng = np.random.default_rng(4)
    hidden = np.zeros((3, len(rig)), dtype=bool)
    hidden[0, :2] = True  # person 0 only in views 2 and 3
    for f in range(0, len(people), 10):
        dets = view_detections(rig, people[f], rng, noise_px=3.0, missed_joint=0.0, hidden=hidden)
        persons = associate(dets.points, dets.confidences, rig)
        assert sorted(_check_frame(persons, dets, people[f], 0.03)) == [0, 1, 2]
        person0 = next(p for p in persons if dets.truth[2][p.views[2]] == 0)
        assert person0.views[0] == -1 and person0.views[1] == -1


def test_ten_people_and_the_per_view_bound(rig, two_people):
    base = two_people[0, 0] - two_people[0, 0, :1] * np.array([1.0, 1.0, 0.0])
    spots = [(x, y) for x in (-1.2, 0.0, 1.2) for y in (-0.8, 0.4, 1.6)] + [(1.2, -2.0)]
    people = np.stack([base + np.array([x, y, 0.0]) for x, y in spots])  # 10 people 1.2 m apart
    rng = np.random.default_rng(5)
    dets = view_detections(rig, people, rng, noise_px=2.0, missed_joint=0.0, min_joints_in_image=17)
    persons = associate(dets.points, dets.confidences, rig)
    found = _check_frame(persons, dets, people, 0.03)
    in_all_views = [p for p in range(10) if all(p in t for t in dets.truth)]
    assert set(in_all_views) <= set(found)
    # 3 detections kept in each view (the most confident): people seen in only two views of a regular
    # grid can agree with a neighbour by chance (epipolar ambiguity), so ask for three views here
    limited = associate(dets.points, dets.confidences, rig, max_per_view=3, min_views=3)
    assert len(limited) <= 4
    assert all(sum(p.views[v] >= 0 for p in limited) <= 3 for v in range(len(rig)))
    _check_frame(limited, dets, people, 0.03)


def test_pair_distances_are_small_for_one_person_and_large_across(rig, two_people):
    frame = two_people[0]
    uv = rig.project(frame)  # (V, P, J, 2)
    cams = [rig[0], rig[1]]
    origins, dirs, axes, focals = [], [], [], []
    for v, cam in enumerate(cams):
        for p in range(2):
            centre, ray = cam.rays(uv[v, p])
            origins.append(centre)
            dirs.append(ray)
            axes.append(cam.R[2])
            focals.append(cam.K[0, 0])
    dist = pair_distances_px(np.array(origins), np.array(dirs), np.array(axes), np.array(focals),
                             np.ones((4, frame.shape[1]), dtype=bool))
    assert dist[0, 2] < 0.5 and dist[1, 3] < 0.5  # the same person in views 0 and 1: exact pixels
    assert dist[0, 3] > 25 and dist[1, 2] > 25
    unusable = np.zeros((4, frame.shape[1]), dtype=bool)
    unusable[:, :2] = True  # two shared joints are too few for an affinity
    assert np.isinf(pair_distances_px(np.array(origins), np.array(dirs), np.array(axes), np.array(focals),
                                      unusable)).all()
