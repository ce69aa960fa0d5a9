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
