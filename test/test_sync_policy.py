"""Approximate-time policy on hand-made stamp sequences (no DDS)."""

import threading

import numpy as np
import pytest

from mvpose_ros.core.timing.sync_policy import ApproximateTimePolicy, CameraSynchronizer, ExactPairer
from mvpose_ros.errors import MvposeError

MS = 1_000_000  # ns per millisecond
PERIOD = 33 * MS


def feed(policy, events):
    """events: (input, stamp_ns) in arrival order; item = (input, stamp). Returns all emitted sets."""
    sets = []
    for index, stamp in events:
        sets += policy.add(index, stamp, (index, stamp))
    return sets


def round_robin(stamps_per_input):
    """Interleave per-input stamp lists frame by frame (input 0 first)."""
    events = []
    for frame in range(max(len(s) for s in stamps_per_input)):
        for i, stamps in enumerate(stamps_per_input):
            if frame < len(stamps) and stamps[frame] is not None:
                events.append((i, stamps[frame]))
    return events


def jittered(num_inputs, frames, jitter_ms, seed=0):
    rng = np.random.default_rng(seed)
    base = 1_000_000 * MS + np.arange(frames) * PERIOD
    return [[int(b + rng.uniform(-jitter_ms, jitter_ms) * MS) for b in base] for _ in range(num_inputs)]


def test_jitter_within_slop_emits_every_frame_with_small_skew():
    stamps = jittered(4, 20, jitter_ms=4)
    policy = ApproximateTimePolicy(4, slop=0.010, queue_size=5)
    sets = feed(policy, round_robin(stamps))
    assert len(sets) == 20 and policy.sets_emitted == 20
    for frame, s in enumerate(sets):
        assert s.stamps_ns == tuple(stamps[i][frame] for i in range(4))
        assert s.skew_ns <= 8 * MS and s.stamp_ns == min(s.stamps_ns)
        assert [item[1] for item in s.items] == list(s.stamps_ns)
    assert policy.sets_dropped == {} and all(d == {} for d in policy.dropped)
    assert policy.last_skew_ns == sets[-1].skew_ns


def test_dropped_frame_on_one_camera_drops_that_set_only():
    stamps = jittered(3, 10, jitter_ms=3, seed=1)
    stamps[1][4] = None  # camera 1 lost frame 4
    policy = ApproximateTimePolicy(3, slop=0.010, queue_size=5)
    sets = feed(policy, round_robin(stamps))
    frames = [round((s.stamps_ns[0] - stamps[0][0]) / PERIOD) for s in sets]
    assert frames == [0, 1, 2, 3, 5, 6, 7, 8, 9]
    assert policy.sets_dropped == {"no_match": 1}
    assert policy.dropped == [{"no_match": 1}, {}, {"no_match": 1}]


def test_late_camera_arriving_after_the_others_still_matches():
    stamps = jittered(3, 6, jitter_ms=3, seed=2)
    events = [(i, s) for i in (0, 1) for s in stamps[i]] + [(2, s) for s in stamps[2]]
    policy = ApproximateTimePolicy(3, slop=0.010, queue_size=8)
    sets = feed(policy, events)
    assert len(sets) == 6
    assert [s.stamps_ns for s in sets] == [tuple(stamps[i][f] for i in range(3)) for f in range(6)]


def test_late_camera_beyond_queue_size_loses_oldest_by_overflow():
    stamps = jittered(2, 8, jitter_ms=2, seed=3)
    events = [(0, s) for s in stamps[0]] + [(1, s) for s in stamps[1]]
    policy = ApproximateTimePolicy(2, slop=0.010, queue_size=3)
    sets = feed(policy, events)
    # input 0 kept its newest 3 (frames 5..7); input 1's frames 0..4 find no partner
    assert [s.stamps_ns[0] for s in sets] == stamps[0][5:]
    assert policy.dropped[0] == {"overflow": 5}
    assert policy.dropped[1] == {"no_match": 5}


def test_out_of_order_and_duplicated_stamps():
    a = [0, PERIOD, 2 * PERIOD, 3 * PERIOD]
    b = [s + 2 * MS for s in a]
    events = [(0, a[1]), (0, a[0]), (0, a[0]), (1, b[0]), (1, b[1]), (1, b[1]), (0, a[2]), (1, b[2]),
              (0, a[2]), (0, a[1]), (0, a[3]), (1, b[3])]
    policy = ApproximateTimePolicy(2, slop=0.005, queue_size=5)
    sets = feed(policy, events)
    assert [s.stamps_ns for s in sets] == list(zip(a, b))
    # a[0] and b[1] queued twice, a[2] again after being emitted -> duplicates; a[1] after a[2] -> late
    assert policy.dropped[0] == {"duplicate": 2, "late": 1} and policy.dropped[1] == {"duplicate": 1}
    # an old stamp arriving after newer sets were emitted is late
    sets = feed(policy, [(1, b[1] + MS)])
    assert sets == [] and policy.dropped[1]["late"] == 1


def test_stamp_jumping_back_resets_queues_and_counts_it():
    first = [[i * PERIOD + 1_000 * MS, i * PERIOD + 1_000 * MS + MS] for i in range(5)]
    events = [(0, f[0]) for f in first] + [(1, f[1]) for f in first[:3]]
    policy = ApproximateTimePolicy(2, slop=0.005, queue_size=10, jump_back=1.0)
    assert len(feed(policy, events)) == 3  # frames 3, 4 of input 0 still queued
    loop = [[i * PERIOD, i * PERIOD + MS] for i in range(3)]  # the bag starts over at t = 0
    sets = feed(policy, round_robin([[f[0] for f in loop], [f[1] for f in loop]]))
    assert policy.resets == 1 and policy.dropped[0] == {"time_jump": 2}
    assert policy.sets_dropped == {"time_jump": 2}  # frames 3 and 4, each waiting for input 1
    assert [s.stamps_ns for s in sets] == [tuple(f) for f in loop]


def test_queue_overflow_keeps_the_newest():
    policy = ApproximateTimePolicy(2, slop=0.005, queue_size=4)
    feed(policy, [(0, i * PERIOD) for i in range(10)])
    assert policy.queued(0) == tuple(i * PERIOD for i in range(6, 10))
    assert policy.dropped[0] == {"overflow": 6}
    sets = feed(policy, [(1, 7 * PERIOD + MS)])
    assert [s.stamps_ns for s in sets] == [(7 * PERIOD, 7 * PERIOD + MS)]
    assert policy.dropped[0] == {"overflow": 6, "no_match": 1}


def test_nearest_message_after_pivot_is_taken_when_closer():
    # input 1 runs at twice the rate: its message nearest to input 0's stamp is taken, older ones drop
    policy = ApproximateTimePolicy(2, slop=0.010, queue_size=10)
    sets = feed(policy, [(1, 0), (1, 16 * MS), (1, 32 * MS), (1, 48 * MS), (0, 30 * MS)])
    assert [s.stamps_ns for s in sets] == [(30 * MS, 32 * MS)]
    assert policy.dropped[1] == {"no_match": 2}
    assert policy.queued(1) == (48 * MS,)


def test_silent_camera_is_left_out_then_recovers():
    stamps = jittered(3, 12, jitter_ms=2, seed=4)
    policy = ApproximateTimePolicy(3, slop=0.010, queue_size=5, min_inputs=2, input_timeout=0.1)
    sets = []
    for frame in range(12):
        for i in range(3):
            if i == 2 and 3 <= frame < 9:  # camera 2 silent for 6 frames (~200 ms)
                continue
            now = (stamps[0][0] + frame * PERIOD) * 1e-9
            sets += policy.add(i, stamps[i][frame], None, now=now)
    present = [s.present for s in sets]
    assert present[:3] == [(True, True, True)] * 3
    # frames 3..5 wait for camera 2 until it times out, then go out as pairs; frame 9's pair leaves
    # before camera 2's first message is back, which then finds no partner; frames 10, 11 are full again
    assert present[3:10] == [(True, True, False)] * 7 and present[10:] == [(True, True, True)] * 2
    assert policy.silent == set() and policy.dropped == [{}, {}, {"no_match": 1}]


def test_min_cameras_not_reached_emits_nothing():
    policy = ApproximateTimePolicy(3, slop=0.010, queue_size=5, min_inputs=3, input_timeout=0.1)
    for frame in range(10):
        for i in (0, 1):
            assert policy.add(i, frame * PERIOD, None, now=frame * PERIOD * 1e-9) == []
    assert policy.silent == {2} and policy.sets_emitted == 0


@pytest.mark.parametrize(
    "kwargs",
    [dict(num_inputs=0, slop=0.01), dict(num_inputs=2, slop=-1.0), dict(num_inputs=2, slop=0.01, queue_size=0),
     dict(num_inputs=2, slop=0.01, min_inputs=3), dict(num_inputs=2, slop=0.01, input_timeout=0.0)],
)
def test_bad_settings_raise_naming_the_parameter(kwargs):
    with pytest.raises(MvposeError, match="sync: "):
        ApproximateTimePolicy(**kwargs)


def test_exact_pairer_pairs_only_identical_stamps():
    pairer = ExactPairer(queue_size=3)
    assert pairer.add(0, 10, "img10") is None
    assert pairer.add(1, 11, "info11") is None
    assert pairer.add(1, 10, "info10") == ("img10", "info10")
    assert pairer.add(0, 12, "img12") is None
    assert pairer.add(1, 12, "info12") == ("img12", "info12")
    assert pairer.dropped == {"unpaired": 1}  # info11 can never pair once 12 paired


def test_camera_synchronizer_pairs_then_matches_and_calls_back_outside_the_lock():
    sync = CameraSynchronizer(["cam_a", "cam_b"], slop=0.005, queue_size=4)
    got = []

    def callback(sync_set):
        got.append(sync_set)
        assert sync.stats()["sets_emitted"] >= 1  # would deadlock if called under the lock

    sync.register_callback(callback)
    thread = threading.Thread(target=lambda: [
        sync.add_image("cam_a", 100 * MS, "ia"), sync.add_info("cam_a", 100 * MS, "fa"),
        sync.add_info("cam_b", 102 * MS, "fb"), sync.add_image("cam_b", 102 * MS, "ib"),
        sync.add_image("cam_b", 200 * MS, "ib2")])
    thread.start()
    thread.join(timeout=5)
    assert not thread.is_alive()
    assert len(got) == 1 and got[0].items == (("ia", "fa"), ("ib", "fb")) and got[0].stamp_ns == 100 * MS
    stats = sync.stats()
    assert stats["sets_emitted"] == 1 and stats["last_skew_s"] == pytest.approx(0.002)
    assert stats["messages_dropped"] == {"cam_a": {}, "cam_b": {}}
    with pytest.raises(MvposeError, match="unknown camera 'cam_z'"):
        sync.add_image("cam_z", 0, None)
    sync.set_slop(0.2)  # at run time: 98 ms apart now matches
    sync.add_image("cam_a", 298 * MS, "ia3")
    sync.add_info("cam_a", 298 * MS, "fa3")
    assert sync.add_info("cam_b", 200 * MS, "fb2")[0].stamps_ns == (298 * MS, 200 * MS)
    with pytest.raises(MvposeError, match="'slop' must be >= 0"):
        sync.set_slop(-0.1)
