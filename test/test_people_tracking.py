"""Tracking several people: identities survive gaps and passing, new people get new ids, exact assignment."""

import itertools

import numpy as np
import pytest

from mvpose_ros.core.people.association import associate
from mvpose_ros.core.people.simulated_detections import on_path, resample_motion, view_detections
from mvpose_ros.core.people.tracking import Tracker, TrackerConfig, assign
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import load_motion, resolve_rig

RATE = 25.0


@pytest.fixture(scope="module")
def rig():
    return resolve_rig("h36m:S9")  # the real Human3.6M cameras


@pytest.fixture(scope="module")
def walk():
    """The shipped real walking clip (H36M S11) at 25 Hz for 6 s, walking in place."""
    motion = load_motion("builtin")
    return resample_motion(motion.joints, motion.fps, RATE, 6.0)


def _run(rig, people, hidden, seed=0, config=None, spurious=0.0):
    """Ids per frame: (F, P) the track id each true person got (-2: no person matched them)."""
    rng = np.random.default_rng(seed)
    tracker = Tracker(config or TrackerConfig())
    out = np.full(people.shape[:2], -2)
    for f in range(len(people)):
        dets = view_detections(rig, people[f], rng, noise_px=3.0, missed_joint=0.05, hidden=hidden[f],
                               spurious=spurious)
        persons = associate(dets.points, dets.confidences, rig)
        poses = np.stack([p.joints for p in persons]) if persons else np.zeros((0, people.shape[2], 3))
        ids = tracker.update(f / RATE, poses)
        for person, track in zip(persons, ids):
            who = {int(dets.truth[v][i]) for v, i in enumerate(person.views) if i >= 0}
            if len(who) == 1 and min(who) >= 0:
                out[f, who.pop()] = track
    return out


def _identities(ids_of_person):
    return set(ids_of_person[ids_of_person >= 0].tolist())


def test_id_kept_through_one_second_unseen(rig, walk):
    people = on_path(walk, (-1.2, 0.2), (1.4, 0.6))[:, None]  # 0.45 m/s
    hidden = np.zeros((len(people), 1, len(rig)), dtype=bool)
    gap = (np.arange(len(people)) >= 50) & (np.arange(len(people)) < 75)  # 2.0 s to 3.0 s: unseen everywhere
    hidden[gap] = True
    ids = _run(rig, people, hidden, spurious=0.3)
    assert (ids[gap] == -2).all()
    assert _identities(ids[:, 0]) == {0}
    assert (ids[80:, 0] == 0).all()


def test_new_person_gets_a_new_id_and_leaving_views_keeps_it(rig, walk):
    a = on_path(walk, (-1.0, -0.6), (1.0, -0.4))
    b = on_path(walk[::-1], (0.6, 1.8), (-0.4, 1.6))
    people = np.stack([a, b], axis=1)
    hidden = np.zeros((len(people), 2, len(rig)), dtype=bool)
    hidden[:50, 1] = True  # person 1 walks in at 2 s
    hidden[75:125, 0, :2] = True  # person 0 out of two views for 2 s
    ids = _run(rig, people, hidden, seed=1)
    assert _identities(ids[:, 0]) == {0}
    assert _identities(ids[:, 1]) == {1}
    assert (ids[:50, 1] == -2).all() and (ids[52:, 1] == 1).all()
    assert (ids[75:125, 0] == 0).all()


def test_two_people_passing_close_keep_their_ids(rig, walk):
    motion = load_motion("builtin")
    other = resample_motion(motion.joints[250:], motion.fps, RATE, 6.0)  # another phase of the gait
    a = on_path(walk, (-1.5, 0.1), (1.7, 0.1))
    b = on_path(other, (1.7, 0.7), (-1.5, 0.7))  # passes person a 0.6 m apart at 3 s
    people = np.stack([a, b], axis=1)
    assert np.min(np.linalg.norm(a[:, 0, :2] - b[:, 0, :2], axis=-1)) < 0.65
    hidden = np.zeros((len(people), 2, len(rig)), dtype=bool)
    for seed in range(2):
        ids = _run(rig, people, hidden, seed=seed, spurious=0.3)
        first, second = _identities(ids[:, 0]), _identities(ids[:, 1])
        assert len(first) == 1 and len(second) == 1 and first != second  # one id each, all along
        assert (ids[2:] >= 0).mean() > 0.98


def test_one_set_ghost_cannot_take_a_hidden_persons_id(walk):
    tracker = Tracker(TrackerConfig())
    pose = walk[0] - walk[0, :1] * np.array([1.0, 1.0, 0.0])
    for k in range(5):
        assert tracker.update(k * 0.04, pose[None])[0] == (0 if k >= 1 else -1)
    ghost = pose + np.array([0.8, 0.0, 0.0])
    assert tracker.update(1.0, ghost[None])[0] == -1  # within the grown gate, but alone: pending only
    assert tracker.update(1.04, pose[None])[0] == -1  # the person is back: first set pending
    assert tracker.update(1.08, pose[None])[0] == 0  # second consistent set: same id
    assert tracker.update(1.12, np.stack([pose, pose + 2.0]))[1] == -1  # someone new: tentative
    assert tracker.update(1.16, np.stack([pose, pose + 2.0])).tolist() == [0, 1]
    assert tracker.longest() == 0


def test_track_expires_after_max_unseen(walk):
    tracker = Tracker(TrackerConfig(max_unseen_s=1.0, min_hits=1))
    pose = walk[0]
    assert tracker.update(0.0, pose[None])[0] == 0
    assert tracker.update(2.5, pose[None])[0] == 1  # 2.5 s later: the old track is gone, a new id
    assert [t.id for t in tracker.tracks] == [1]


def test_assign_is_exact():
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 5, 6):
        for _ in range(20):
            cost = rng.uniform(0, 10, (n, n))
            best = min(sum(cost[i, p[i]] for i in range(n)) for p in itertools.permutations(range(n)))
            column = assign(cost)
            assert sorted(column.tolist()) == list(range(n))
            assert np.isclose(cost[np.arange(n), column].sum(), best)
    assert assign(np.zeros((0, 0))).shape == (0,)
    with pytest.raises(MvposeError, match="square finite"):
        assign(np.full((2, 2), np.inf))


def test_bad_input_is_refused_by_name(walk):
    tracker = Tracker()
    tracker.update(1.0, walk[:1])
    with pytest.raises(MvposeError, match="not after the previous"):
        tracker.update(0.5, walk[:1])
    with pytest.raises(MvposeError, match=r"\(P, J, 3\)"):
        tracker.update(2.0, walk[0])
    assert tracker.update(2.0, np.zeros((0, 17, 3))).shape == (0,)
    with pytest.raises(MvposeError, match="gate_m"):
        TrackerConfig(gate_m=-1.0)
    with pytest.raises(MvposeError, match="min_hits"):
        TrackerConfig(min_hits=0)
    assert TrackerConfig.from_mapping({"gate_m": 0.4, "max_unseen_s": 1.5}).max_unseen_s == 1.5
    with pytest.raises(MvposeError, match="people_tracker: unknown key.*'max_age'"):
        TrackerConfig.from_mapping({"max_age": 10})
    with pytest.raises(MvposeError, match="'gate_m'"):
        TrackerConfig.from_mapping({"gate_m": "far"})
    with pytest.raises(MvposeError, match="mapping"):
        TrackerConfig.from_mapping([1, 2])
    nan_pose = np.full((1, 17, 3), np.nan)
    assert tracker.update(3.0, nan_pose)[0] == -1  # no joints: a tentative track, nothing matched
