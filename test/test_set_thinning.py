"""The 2D nodes' shared thinning under overload (ros.set_thinning): the same sets dropped on every node.

Two nodes are simulated as queues in one event loop: sets every 0.1 s; node A needs 0.15 s per set (it
cannot keep up), node B 0.05 s; a dropped set costs 1 ms; each node hears the other's level with its
set report. Without thinning A's queue delay grows without bound; with it, it stays bounded and the
sets that only one node answers are few.
"""

import heapq

import numpy as np
import pytest

from mvpose_ros.ros.set_thinning import KEEP, MAX_LEVEL, SetThinning, stamp_phase

PERIOD, SERVICE, SKIP = 0.1, {"A": 0.15, "B": 0.05}, 0.001


def test_stamp_phase_is_fixed_and_spread_over_the_unit_interval():
    stamps = 1_700_000_000_000_000_000 + np.arange(20000) * 33_333_333
    phases = np.array([stamp_phase(int(s)) for s in stamps])
    assert phases.min() >= 0.0 and phases.max() < 1.0
    assert stamp_phase(int(stamps[7])) == phases[7]
    assert abs(phases.mean() - 0.5) < 0.01 and abs(np.mean(phases < 0.25) - 0.25) < 0.01


def test_off_keeps_every_set():
    thinning = SetThinning(0.0)
    assert all(thinning.keep(k, 100.0, float(k)) for k in range(100)) and thinning.skipped == 0


def test_a_peer_level_is_applied_and_forgotten_after_its_timeout():
    thinning = SetThinning(0.5, peer_timeout=5.0)
    thinning.note_peer(("cam_1",), 3, 1000, 900, now=10.0)  # level 3 from stamp 1000 ns
    assert thinning.level_at(999, 12.0) == 0 and thinning.level_at(1000, 12.0) == 3
    assert thinning.level_at(5000, 15.5) == 0  # not heard from for 5.5 s: forgotten
    kept = [thinning.keep(1000 + k * 33_333_333, 0.0, 12.0) for k in range(4000)]
    assert abs(np.mean(kept) - KEEP ** 3) < 0.03
    thinning.note_peer(("cam_1",), 99, 2000, 1900, now=20.0)
    assert thinning.level_at(1500, 20.0) == 3 and thinning.level_at(2000, 20.0) == MAX_LEVEL


def test_a_set_or_two_waiting_behind_the_current_one_is_not_an_overload():
    """A closed loop on a busy host: every set waits about one set's work (0.4 s), above max_delay 0.3 s."""
    thinning = SetThinning(0.3)
    for k in range(200):
        assert thinning.keep(k * 100_000_000, 0.4, 0.1 * k)
        thinning.note_work(0.4)
    assert thinning.level == 0 and thinning.skipped == 0
    eager = SetThinning(0.3, queued=0.0)  # the delay alone decides
    kept = []
    for k in range(200):
        kept.append(eager.keep(k * 100_000_000, 0.4, 0.1 * k))
        eager.note_work(0.4)
    assert eager.level > 0 and not all(kept)


def test_a_restarted_stream_forgets_the_levels():
    thinning = SetThinning(0.3, queued=0.0)
    for k in range(50):
        thinning.keep(10**12 + k * 100_000_000, 5.0, 0.1 * k)
    assert thinning.level > 0
    thinning.note_peer(("cam_1",), 4, 10**12, 10**12, now=5.0)
    assert thinning.keep(0, None, 5.0) and thinning.level == 0 and thinning.level_at(0, 5.0) == 0


def _simulate(max_delay: float, duration: float = 60.0) -> tuple[dict, dict]:
    """Each node's {stamp index: kept} and its queue delays, for sets offered every PERIOD s."""
    nodes = {name: SetThinning(max_delay) for name in SERVICE}
    free = dict.fromkeys(SERVICE, 0.0)  # when each node is done with its current set
    answered = {name: {} for name in SERVICE}
    delays = {name: [] for name in SERVICE}
    reports: list[tuple[float, str, int, int, int]] = []  # (arrival, sender, level, from_ns, stamp): heard by the other
    queues = {name: list(range(int(duration / PERIOD))) for name in SERVICE}
    while any(queues.values()):
        name = min((n for n in SERVICE if queues[n]), key=lambda n: max(free[n], queues[n][0] * PERIOD))
        k = queues[name].pop(0)
        start = max(free[name], k * PERIOD)
        while reports and reports[0][0] <= start:
            heard, sender, level, from_ns, position = heapq.heappop(reports)
            for other in SERVICE:
                if other != sender:
                    nodes[other].note_peer((sender,), level, from_ns, position, heard)
        delays[name].append(start - k * PERIOD)
        stamp = 1_000_000_000 + k * int(PERIOD * 1e9)
        keep = nodes[name].keep(stamp, start - k * PERIOD, start)
        answered[name][k] = keep
        free[name] = start + (SERVICE[name] if keep else SKIP)
        if keep:
            nodes[name].note_work(SERVICE[name])
        heapq.heappush(reports, (free[name] + 0.002, name, nodes[name].level, nodes[name].from_ns, stamp))
    return answered, delays


def test_without_thinning_the_slow_node_falls_behind_without_bound():
    _, delays = _simulate(0.0)
    assert delays["A"][-1] > 15.0 and max(delays["B"]) < 0.06


@pytest.mark.parametrize("max_delay", [0.3, 1.0])
def test_thinning_bounds_the_slow_nodes_delay_and_both_drop_the_same_sets(max_delay):
    answered, delays = _simulate(max_delay)
    assert max(delays["A"]) < max_delay + 3.0  # bounded (15+ s without thinning)
    stamps = sorted(answered["A"])
    a = np.array([answered["A"][k] for k in stamps])
    b = np.array([answered["B"][k] for k in stamps])
    dropped = ~a & ~b
    assert dropped.mean() > 0.2  # A can take 2 of 3 sets: about a third must go
    assert a.mean() < 1.0 / (SERVICE["A"] / PERIOD) + 0.05  # ... and A works on at most what it can
    assert np.mean(a != b) < 0.02 * dropped.mean()  # half sets: hardly any next to the whole sets dropped
