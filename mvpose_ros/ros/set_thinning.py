"""Dropping the same sets on every 2D node under overload (no rclpy: plain Python, testable alone).

When the 2D stage is split over processes (camera subsets, ``ros.people_reports``) and the sets come
faster than one of them can work, each process's DDS queues overflow on their own: one set's halves are
lost on different nodes, people_node gets half sets (a person seen by two cameras of different halves
is lost with them) and waits ``set_timeout`` for reports that never come. ``SetThinning`` makes the
drop a decision on the set stamp that every node takes alike:

- each node measures its queue delay, the time from sync_node's publication of a set report to the
  node starting on that set; above ``max_delay`` and ``queued`` times its own work per set (so a set or
  two waiting behind the current one, as in a closed loop on a busy host, is not an overload) and still
  growing, the node raises its thinning ``level`` to what its own pace asks for (its work per set against
  the sets' stamp interval, with a tenth to spare; at least one more); after ``lower_after`` seconds under
  half that bound, lowers it by one while its pace allows. A change takes effect from a stamp ``margin``
  seconds beyond the newest set any node has reported (the others are ahead of a node that falls behind),
  so they hear of it (in its set reports: ``level``, ``from_ns``, with the report's stamp its position)
  before they reach those sets; the next change waits until this one is in effect here, then ``hold``
  seconds;
- a set's level is the highest of every node's level in effect at its stamp (peers heard from in the
  last ``peer_timeout`` seconds); a set is kept when ``stamp_phase(stamp)`` (a hash of the stamp in
  [0, 1)) lies below ``KEEP ** level``: the same sets on every node, and the sets kept at a higher level
  are a subset of those kept at a lower one, so a change heard late costs only the sets between the two
  thresholds, answered by some nodes and not others. The sets a node had queued before its change took
  effect are worked on at the old level: a backlog drains, it is not dropped in halves.

``max_delay`` 0 turns it off (nothing is dropped here; the DDS queues still drop what overflows them).
"""

from __future__ import annotations

import numpy as np

__all__ = ["KEEP", "MAX_LEVEL", "QUEUED", "SetThinning", "stamp_phase"]

#: Share of the sets kept per level: level L keeps KEEP ** L of them.
KEEP = 0.75
MAX_LEVEL = 10
_MASK = (1 << 64) - 1
#: Default ``queued``: a queue delay under this many times the node's own work per set is not an overload.
QUEUED = 3.0
#: A stamp this far (ns) before the newest one is a restarted stream: every level and position is forgotten.
_RESTART_NS = 1_000_000_000
#: Level changes remembered per node (the sets in flight span a few).
_HISTORY = 16


def stamp_phase(stamp_ns: int) -> float:
    """A fixed pseudo-random number in [0, 1) for a stamp (splitmix64 of it): the same on every node."""
    z = (int(stamp_ns) + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return ((z ^ (z >> 31)) >> 11) / float(1 << 53)


class SetThinning:
    """One 2D node's side of the shared thinning; see the module docstring. Times in seconds (monotonic)."""

    def __init__(self, max_delay: float, queued: float = QUEUED, hold: float = 1.0, lower_after: float = 3.0,
                 margin: float = 0.5, peer_timeout: float = 5.0) -> None:
        self.max_delay, self.queued = float(max_delay), float(queued)
        self.hold, self.lower_after = float(hold), float(lower_after)
        self.margin, self.peer_timeout = float(margin), float(peer_timeout)
        self.changes: list[tuple[int, int]] = [(-(1 << 63), 0)]  # (from stamp ns, level), oldest first
        self.peers: dict[tuple[str, ...], tuple[list[tuple[int, int]], int, float]] = {}  # changes, position, heard
        self.kept = 0
        self.skipped = 0
        self.position: int | None = None  # the newest stamp this node started on
        self._period: float | None = None  # EMA of the sets' stamp interval (s)
        self._work: float | None = None  # EMA of this node's seconds per set worked on
        self._in_effect: float | None = 0.0  # when the latest change took effect here (None: not yet)
        self._delay_at_change = 0.0
        self._calm_since: float | None = None

    @property
    def level(self) -> int:
        """This node's latest level (in effect from ``changes[-1][0]``)."""
        return self.changes[-1][1]

    @property
    def from_ns(self) -> int:
        """The stamp from which ``level`` holds."""
        return self.changes[-1][0]

    def note_peer(self, group: tuple[str, ...], level: int, from_ns: int, position_ns: int, now: float) -> None:
        """Another node's latest change and position (the stamp of its set report), from its set report."""
        changes = self.peers.get(tuple(group), ([(-(1 << 63), 0)], 0, now))[0]
        if int(from_ns) > changes[-1][0]:
            changes.append((int(from_ns), max(0, min(MAX_LEVEL, int(level)))))
            del changes[:-_HISTORY]
        self.peers[tuple(group)] = (changes, int(position_ns), now)

    def note_work(self, seconds: float) -> None:
        """This node's time on one set it worked on (its pace)."""
        self._work = seconds if self._work is None else 0.8 * self._work + 0.2 * seconds

    def level_at(self, stamp_ns: int, now: float) -> int:
        """The level of the set of ``stamp_ns``: the highest of this node's and the recent peers' at that stamp."""
        schedules = [self.changes] + [c for c, _, heard in self.peers.values() if now - heard <= self.peer_timeout]
        return max(_level_at(changes, stamp_ns) for changes in schedules)

    def needed_level(self) -> int:
        """The lowest level at which this node's pace keeps up with the sets (a tenth to spare); 0 unmeasured."""
        if not self._work or not self._period:
            return 0
        share = 0.9 * self._period / self._work
        return 0 if share >= 1.0 else min(MAX_LEVEL, int(np.ceil(np.log(share) / np.log(KEEP))))

    def _change(self, level: int, now: float, delay: float) -> None:
        level = max(0, min(MAX_LEVEL, level))
        if level == self.level:
            return
        newest = max([self.position or 0] + [pos for _, pos, heard in self.peers.values()
                                              if now - heard <= self.peer_timeout])
        self.changes.append((max(newest + int(self.margin * 1e9), self.from_ns + 1), level))
        del self.changes[:-_HISTORY]
        self._in_effect, self._delay_at_change, self._calm_since = None, delay, None

    def _update(self, stamp_ns: int, delay: float, now: float) -> None:
        if self._in_effect is None:
            if stamp_ns < self.from_ns:
                return  # the latest change is not in effect yet: wait for it
            self._in_effect = now
        bound = max(self.max_delay, self.queued * (self._work or 0.0))
        if delay > bound:
            self._calm_since = None
            if now - self._in_effect >= self.hold and (self.level == 0 or delay >= self._delay_at_change):
                self._change(max(self.level + 1, self.needed_level()), now, delay)
        elif delay < 0.5 * bound:
            self._calm_since = now if self._calm_since is None else self._calm_since
            if self.level > self.needed_level() and now - max(self._calm_since, self._in_effect) >= self.lower_after:
                self._change(self.level - 1, now, delay)
        else:
            self._calm_since = None

    def keep(self, stamp_ns: int, delay: float | None, now: float) -> bool:
        """Whether to work on the set of ``stamp_ns``; ``delay`` its queue delay (None: unknown, no update)."""
        if self.max_delay <= 0.0:
            self.kept += 1
            return True
        if self.position is not None and stamp_ns < self.position - _RESTART_NS:  # a restarted stream (bag)
            self.changes, self.peers, self.position, self._period, self._in_effect = [(-(1 << 63), 0)], {}, None, \
                None, 0.0
        if self.position is not None and stamp_ns > self.position:
            step = (stamp_ns - self.position) * 1e-9
            self._period = step if self._period is None else 0.8 * self._period + 0.2 * step
        self.position = stamp_ns if self.position is None else max(self.position, stamp_ns)
        if delay is not None:
            self._update(stamp_ns, delay, now)
        keep = stamp_phase(stamp_ns) < KEEP ** self.level_at(stamp_ns, now)
        self.kept += keep
        self.skipped += not keep
        return keep

    def stats(self) -> dict:
        """JSON-ready counters."""
        return {"level": self.level, "kept": self.kept, "skipped": self.skipped,
                "needed_level": self.needed_level()}


def _level_at(changes: list[tuple[int, int]], stamp_ns: int) -> int:
    """The level of a change list (oldest first) at a stamp; before the oldest kept change, that one's."""
    level = changes[0][1]
    for start, value in changes:
        if start > stamp_ns:
            break
        level = value
    return level
