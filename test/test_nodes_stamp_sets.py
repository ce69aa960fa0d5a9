"""Exact-stamp assembly of per-camera parts into sets: complete, reported, partial, dropped, degraded."""

from mvpose_ros.ros.stamp_sets import StampAssembler


def parts(assembler, stamp, cams, now, kinds=("maps", "info")):
    out = []
    for cam in cams:
        for kind in kinds:
            out += assembler.add(stamp, cam, kind, (cam, kind, stamp), now)
    return out


def test_sets_complete_when_every_camera_has_every_part():
    a = StampAssembler(["a", "b"], ("maps", "info"), timeout=0.5, camera_timeout=1.0)
    assert parts(a, 10, ["a"], 0.0) == []
    done = parts(a, 10, ["b"], 0.01)
    assert [s.stamp_ns for s in done] == [10] and set(done[0].cameras) == {"a", "b"}
    assert a.stats() == {"sets_emitted": 1, "sets_partial": 0, "sets_dropped": {}, "pending": 0}
    assert parts(a, 10, ["a"], 0.02) == [] and a.dropped == {"late": 2}


def test_reports_decide_which_cameras_a_set_waits_for():
    a = StampAssembler(["a", "b", "c"], ("maps",), timeout=5.0, camera_timeout=5.0)
    assert a.expect(20, ["a", "b"], 0.0) == []
    assert parts(a, 20, ["a"], 0.0, ("maps",)) == []
    assert [s.stamp_ns for s in parts(a, 20, ["b"], 0.0, ("maps",))] == [20]
    # once reports come, a set whose report is late waits for it even when all cameras are there
    assert parts(a, 30, ["a", "b", "c"], 0.1, ("maps",)) == []
    assert [s.stamp_ns for s in a.expect(30, ["a", "b", "c"], 0.1)] == [30]


def test_stale_sets_are_flushed_partial_or_dropped_in_order():
    a = StampAssembler(["a", "b", "c"], ("maps",), global_parts=("gt",), timeout=0.5, camera_timeout=10.0,
                       min_cameras=2)
    parts(a, 1, ["a", "b"], 0.0, ("maps",))
    a.add(1, None, "gt", "g1", 0.0)
    parts(a, 2, ["a"], 0.0, ("maps",))
    a.add(2, None, "gt", "g2", 0.0)
    assert a.poll(0.2) == [] and a.poll(0.4) == []
    flushed = a.poll(0.6)
    assert [s.stamp_ns for s in flushed] == [1] and flushed[0].globals == {"gt": "g1"}
    assert a.stats()["sets_partial"] == 1 and a.dropped == {"incomplete": 1} and a.pending == {}


def test_a_camera_left_behind_in_stamp_time_is_not_waited_for_and_is_degraded():
    ms = 1_000_000
    a = StampAssembler(["a", "b"], ("maps",), timeout=10.0, camera_timeout=0.3)
    parts(a, 0, ["a", "b"], 0.0, ("maps",))
    assert parts(a, 100 * ms, ["a"], 0.1, ("maps",)) == []  # b is only 0.1 s behind: wait for it
    assert a.degraded(0.2) == [] and a.lagging() == []
    done = parts(a, 400 * ms, ["a"], 0.4, ("maps",))  # b is now 0.4 s behind: sets go on without it
    assert [s.stamp_ns for s in done] == [100 * ms, 400 * ms] and a.lagging() == ["b"]
    assert a.degraded(0.45) == ["b"]  # silent 0.45 s of wall time
    parts(a, 500 * ms, ["a", "b"], 0.5, ("maps",))
    assert a.degraded(0.5) == [] and a.lagging() == []


def test_a_stalled_consumer_does_not_take_queued_cameras_for_dead_ones():
    ms = 1_000_000
    a = StampAssembler(["a", "b"], ("maps",), timeout=60.0, camera_timeout=0.3)
    parts(a, 0, ["a", "b"], 0.0, ("maps",))
    # the consumer was busy for 5 s: the next set's parts arrive late, one camera at a time
    assert parts(a, 100 * ms, ["a"], 5.0, ("maps",)) == []
    assert [s.stamp_ns for s in parts(a, 100 * ms, ["b"], 5.0, ("maps",))] == [100 * ms]
    assert a.dropped == {}
    # a set pending through a stall gets a new grace period instead of being flushed at once
    s = StampAssembler(["a", "b"], ("maps",), timeout=0.5, camera_timeout=10.0, min_cameras=2)
    parts(s, 1, ["a"], 0.0, ("maps",))
    assert s.poll(3.0) == [] and s.pending  # first call after 3 s: a stall, not a stale set
    assert [e.stamp_ns for e in parts(s, 1, ["b"], 3.01, ("maps",))] == [1] and s.dropped == {}


def test_a_restarted_source_is_accepted():
    a = StampAssembler(["a"], ("maps",))
    assert parts(a, 5 * 10**9, ["a"], 0.0, ("maps",))
    assert parts(a, 1, ["a"], 0.1, ("maps",))  # 5 s back: a looping bag, not a late part


def test_stamp_pairs_match_exact_stamps_and_count_what_never_will():
    from mvpose_ros.ros.stamp_sets import StampPairs

    pairs = StampPairs(("pose", "gt"), max_waiting=3)
    assert pairs.add("gt", 10, "g10") is None and pairs.add("gt", 20, "g20") is None
    assert pairs.add("pose", 20, "p20") == ("p20", "g20")  # either order; the first side's value first
    assert pairs.waiting == {"pose": {}, "gt": {}} and pairs.unmatched == {"pose": 0, "gt": 1}  # g10 never will
    assert pairs.add("pose", 30, "p30") is None and pairs.add("gt", 30, "g30") == ("p30", "g30")
    for stamp in range(40, 90, 10):  # no ground truth at all: bounded, the oldest poses given up on
        pairs.add("pose", stamp, stamp)
    assert sorted(pairs.waiting["pose"]) == [60, 70, 80] and pairs.unmatched == {"pose": 2, "gt": 1}
