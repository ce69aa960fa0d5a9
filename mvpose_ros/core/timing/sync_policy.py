"""Approximate-time synchronization of N stamped streams (pure Python, no rclpy).

Same contract as message_filters' ApproximateTimeSynchronizer: one bounded, stamp-ordered queue per
input; a set is emitted when every (active) input holds a message and the set's spread is within
``slop``; messages that can no longer join a set are dropped and counted. Differences that matter:

- Matching is pivot-based, O(N * queue) per set, not a search over the product of queued stamps.
  Pivot P = the newest of the queue heads. Every input has nothing older than its head, so no set can
  hold a message older than P - slop: those are pruned. Each input then contributes its newest message
  at or before P (always within slop of P), or the first message after P when that one is nearer and
  the set's spread stays within slop. Sets are emitted as soon as they are complete (low latency); a
  message arriving later that would have matched better does not undo an emitted set.
- Per camera, an exact-stamp pairing of Image + CameraInfo comes first (``ExactPairer``); the
  ``CameraSynchronizer`` matches the pairs across cameras and is thread-safe: its lock is taken with
  ``with`` and user callbacks run after the lock is released.
- Inputs silent for longer than ``input_timeout`` seconds (arrival time) are left out of sets while at
  least ``min_inputs`` remain; an input recovers with its next message.
- A stamp that jumps back by more than ``jump_back`` seconds (a looping bag) clears all queues and is
  counted as a reset.
- Slop and frame rate (cameras that are not hardware-synchronized): camera i captures frame k at
  k*T + o_i + jitter. When every set's true spread D (offsets + jitter) is below T/2, any slop s with
  D <= s < T - D groups each frame's views and never a view of the next frame (that spread is at least
  T - D > s). ``slop_periods`` = f > 0 makes the slop follow the measured frame period:
  s = max(slop, f * T), T the median of the inputs' recent stamp intervals (``slop_for_period``), so a
  rig switched from 30 to 10 fps keeps grouping; f = 0.5 accepts spreads up to just below half a
  period, the most any synchronizer can tell apart. The fixed ``slop`` is the floor; no set is matched
  before the first period is measured (two frames of one input), so the first frames are not lost.

Stamps are integer ns (exact pairing is exact); arrival times ``now`` are float seconds on a monotonic
clock, the stamp standing in when omitted (replay, tests). Sets dropped are counted per reason as
clusters of discarded stamps within slop.
"""

from __future__ import annotations

import threading
from bisect import bisect_left, bisect_right
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from mvpose_ros.errors import MvposeError

__all__ = [
    "DROP_REASONS",
    "slop_for_period",
    "SyncSet",
    "ApproximateTimePolicy",
    "ExactPairer",
    "CameraSynchronizer",
]

#: Why a message was dropped: no partner within slop, queue full (oldest goes), older than what was
#: already emitted, same stamp twice, queues cleared by a stamp jumping back, input went silent,
#: Image or CameraInfo without its exact-stamp partner.
DROP_REASONS = ("no_match", "overflow", "late", "duplicate", "time_jump", "silent", "unpaired")


@dataclass(frozen=True)
class SyncSet:
    """One synchronized set.

    ``stamps_ns`` and ``items`` have one entry per input, ``None`` for an input left out (silent).
    ``stamp_ns`` is the shared set stamp: the earliest capture stamp in the set, so that latency
    measured from it is the age of the oldest image.
    """

    stamp_ns: int
    stamps_ns: tuple[int | None, ...]
    items: tuple[Any, ...]

    @property
    def skew_ns(self) -> int:
        """Spread of the set: newest minus oldest member stamp (ns)."""
        present = [s for s in self.stamps_ns if s is not None]
        return max(present) - min(present)

    @property
    def present(self) -> tuple[bool, ...]:
        """Per input: whether it has a member in this set."""
        return tuple(s is not None for s in self.stamps_ns)


def slop_for_period(period_s: float, fraction: float = 0.5, floor_s: float = 0.0) -> float:
    """The slop (s) for a frame period: ``fraction`` of it, at least ``floor_s`` (module docstring).

    Raises MvposeError for a fraction outside [0, 0.5] (beyond half a period views of two frames mix).
    """
    if not 0.0 <= fraction <= 0.5:
        raise MvposeError(f"sync: parameter 'slop_periods' must be in [0, 0.5], got {fraction}")
    return max(float(floor_s), fraction * float(period_s))


#: Recent stamp intervals kept per input for the frame-period estimate.
PERIOD_WINDOW = 16


def _count_clusters(stamps: list[int], gap: int) -> int:
    """Number of groups in ``stamps`` when neighbours closer than ``gap`` belong together."""
    if not stamps:
        return 0
    ordered = sorted(stamps)
    return 1 + sum(1 for a, b in zip(ordered, ordered[1:]) if b - a > gap)


class ApproximateTimePolicy:
    """Approximate-time matching of ``num_inputs`` streams; not thread-safe (see CameraSynchronizer).

    ``slop`` and ``input_timeout`` / ``jump_back`` are seconds; ``min_inputs`` defaults to all inputs.
    Raises MvposeError on a bad setting.
    """

    def __init__(
        self,
        num_inputs: int,
        slop: float,
        queue_size: int = 10,
        min_inputs: int | None = None,
        input_timeout: float | None = None,
        jump_back: float = 1.0,
        slop_periods: float = 0.0,
    ) -> None:
        if num_inputs < 1:
            raise MvposeError(f"sync: need at least one input, got {num_inputs}")
        slop_for_period(0.0, slop_periods)  # checks the fraction
        self.slop_periods = float(slop_periods)
        self._intervals: list[deque[int]] = [deque(maxlen=PERIOD_WINDOW) for _ in range(num_inputs)]
        self.period_ns: int | None = None
        self.set_slop(slop)
        if queue_size < 1:
            raise MvposeError(f"sync: parameter 'queue_size' must be >= 1, got {queue_size}")
        min_inputs = num_inputs if not min_inputs else min_inputs
        if not 1 <= min_inputs <= num_inputs:
            raise MvposeError(f"sync: parameter 'min_cameras' must be in 1..{num_inputs}, got {min_inputs}")
        if input_timeout is not None and not input_timeout > 0:
            raise MvposeError(f"sync: parameter 'camera_timeout' must be > 0 s, got {input_timeout}")
        if not jump_back > 0:
            raise MvposeError(f"sync: parameter 'jump_back' must be > 0 s, got {jump_back}")
        self.num_inputs = num_inputs
        self.queue_size = queue_size
        self.min_inputs = min_inputs
        self.input_timeout = input_timeout
        self.jump_back_ns = round(jump_back * 1e9)
        self._stamps: list[list[int]] = [[] for _ in range(num_inputs)]
        self._items: list[list[Any]] = [[] for _ in range(num_inputs)]
        self._last_emitted: list[int | None] = [None] * num_inputs
        self._newest_seen: list[int | None] = [None] * num_inputs
        self._last_arrival: list[float | None] = [None] * num_inputs
        self._last_set_max: int | None = None
        self._start: float | None = None
        self.silent: set[int] = set()
        self.sets_emitted = 0
        self.sets_dropped: dict[str, int] = {}
        self.dropped: list[dict[str, int]] = [{} for _ in range(num_inputs)]
        self.resets = 0
        self.last_skew_ns: int | None = None

    def set_slop(self, slop: float) -> None:
        """Change the largest allowed spread of a set (s); raises MvposeError when negative."""
        if not slop >= 0:
            raise MvposeError(f"sync: parameter 'slop' must be >= 0 s, got {slop}")
        self.base_slop_ns = round(slop * 1e9)
        self._follow_period()

    def _follow_period(self) -> None:
        """slop_ns = max(slop, slop_periods * the median recent stamp interval of all inputs)."""
        self.slop_ns = self.base_slop_ns
        intervals = sorted(d for queue in self._intervals for d in queue)
        if self.slop_periods > 0 and intervals:
            self.period_ns = intervals[len(intervals) // 2]
            self.slop_ns = round(slop_for_period(self.period_ns, self.slop_periods, self.base_slop_ns))

    # -- bookkeeping -------------------------------------------------------------------------
    def _drop(self, index: int, reason: str, count: int = 1) -> None:
        if count:
            self.dropped[index][reason] = self.dropped[index].get(reason, 0) + count

    def _count_sets(self, reason: str, count: int) -> None:
        self.sets_dropped[reason] = self.sets_dropped.get(reason, 0) + count

    def _clear(self, index: int, reason: str) -> None:
        self._drop(index, reason, len(self._stamps[index]))
        self._stamps[index].clear()
        self._items[index].clear()

    def reset(self) -> None:
        """Clear all queues (counted as ``time_jump`` drops) and forget what was emitted."""
        queued = [s for stamps in self._stamps for s in stamps]
        if queued:
            self._count_sets("time_jump", _count_clusters(queued, self.slop_ns))
        for i in range(self.num_inputs):
            self._clear(i, "time_jump")
        self._last_emitted = [None] * self.num_inputs
        self._newest_seen = [None] * self.num_inputs
        self._last_set_max = None
        self.resets += 1

    def queued(self, index: int) -> tuple[int, ...]:
        """Stamps (ns) queued for input ``index``, oldest first."""
        return tuple(self._stamps[index])

    # -- input -------------------------------------------------------------------------------
    def add(self, index: int, stamp_ns: int, item: Any, now: float | None = None) -> list[SyncSet]:
        """Queue ``item`` stamped ``stamp_ns`` on input ``index``; return the sets now complete."""
        if not 0 <= index < self.num_inputs:
            raise MvposeError(f"sync: input index {index} is not in 0..{self.num_inputs - 1}")
        stamp_ns = int(stamp_ns)
        now = stamp_ns * 1e-9 if now is None else now
        self._start = now if self._start is None else self._start
        self._last_arrival[index] = now
        self.silent.discard(index)
        newest = self._newest_seen[index]
        if newest is not None and newest - stamp_ns > self.jump_back_ns:
            self.reset()
            newest = None
        if self._is_stale(index, stamp_ns):
            return self._match(now)
        stamps = self._stamps[index]
        position = bisect_left(stamps, stamp_ns)
        stamps.insert(position, stamp_ns)
        self._items[index].insert(position, item)
        self._newest_seen[index] = stamp_ns if newest is None else max(newest, stamp_ns)
        if self.slop_periods > 0 and newest is not None and stamp_ns > newest:
            self._intervals[index].append(stamp_ns - newest)
            self._follow_period()
        if len(stamps) > self.queue_size:
            del stamps[0], self._items[index][0]
            self._drop(index, "overflow")
        return self._match(now)

    def _is_stale(self, index: int, stamp_ns: int) -> bool:
        """Drop (and count) a duplicate stamp or one too old to join any future set."""
        last = self._last_emitted[index]
        stamps = self._stamps[index]
        position = bisect_left(stamps, stamp_ns)
        if stamp_ns == last or (position < len(stamps) and stamps[position] == stamp_ns):
            self._drop(index, "duplicate")
            return True
        too_old = self._last_set_max is not None and stamp_ns < self._last_set_max - self.slop_ns
        if (last is not None and stamp_ns < last) or too_old:
            self._drop(index, "late")
            return True
        return False

    def poll(self, now: float) -> list[SyncSet]:
        """Re-check which inputs are silent at arrival time ``now`` and return sets now complete."""
        return self._match(now)

    # -- matching ----------------------------------------------------------------------------
    def _update_silence(self, now: float) -> None:
        if self.input_timeout is None or self._start is None:
            return
        for i in range(self.num_inputs):
            ref = self._last_arrival[i] if self._last_arrival[i] is not None else self._start
            if i not in self.silent and now - ref > self.input_timeout:
                self.silent.add(i)
                self._clear(i, "silent")

    def _match(self, now: float) -> list[SyncSet]:
        self._update_silence(now)
        active = [i for i in range(self.num_inputs) if i not in self.silent]
        sets: list[SyncSet] = []
        if len(active) < self.min_inputs or (self.slop_periods > 0 and self.period_ns is None):
            return sets  # a slop that follows the frame rate waits for the first period measured
        while all(self._stamps[i] for i in active):
            pivot = max(self._stamps[i][0] for i in active)
            if self._prune(active, pivot - self.slop_ns):
                continue
            sets.append(self._emit(active, pivot))
        return sets

    def _prune(self, active: list[int], lowest: int) -> bool:
        """Drop messages older than ``lowest`` (no set can hold them); True if any were dropped."""
        pruned: list[int] = []
        for i in active:
            k = bisect_left(self._stamps[i], lowest)
            if k:
                pruned.extend(self._stamps[i][:k])
                del self._stamps[i][:k], self._items[i][:k]
                self._drop(i, "no_match", k)
        if pruned:
            self._count_sets("no_match", _count_clusters(pruned, self.slop_ns))
        return bool(pruned)

    def _emit(self, active: list[int], pivot: int) -> SyncSet:
        """Take one message per active input around ``pivot`` (all heads lie in [pivot - slop, pivot])."""
        before = {i: bisect_right(self._stamps[i], pivot) - 1 for i in active}
        chosen = dict(before)
        for i in active:
            after = before[i] + 1
            stamps = self._stamps[i]
            if after < len(stamps) and stamps[after] - pivot < pivot - stamps[before[i]]:
                chosen[i] = after
        picked = [self._stamps[i][chosen[i]] for i in active]
        if max(picked) - min(picked) > self.slop_ns:
            chosen = before
        stamps_out: list[int | None] = [None] * self.num_inputs
        items_out: list[Any] = [None] * self.num_inputs
        for i in active:
            k = chosen[i]
            stamps_out[i], items_out[i] = self._stamps[i][k], self._items[i][k]
            self._drop(i, "no_match", k)
            del self._stamps[i][: k + 1], self._items[i][: k + 1]
            self._last_emitted[i] = stamps_out[i]
        present = [s for s in stamps_out if s is not None]
        result = SyncSet(stamp_ns=min(present), stamps_ns=tuple(stamps_out), items=tuple(items_out))
        self._last_set_max = max(present)
        self.sets_emitted += 1
        self.last_skew_ns = result.skew_ns
        return result


class ExactPairer:
    """Pairs two streams (e.g. Image and CameraInfo of one camera) on identical stamps.

    Each side keeps at most ``queue_size`` unpaired messages (oldest dropped). When a pair forms at
    stamp s, unpaired messages older than s on either side are dropped: in-order streams never pair them.
    """

    def __init__(self, queue_size: int = 10) -> None:
        if queue_size < 1:
            raise MvposeError(f"sync: parameter 'queue_size' must be >= 1, got {queue_size}")
        self.queue_size = queue_size
        self._pending: tuple[dict[int, Any], dict[int, Any]] = ({}, {})
        self.dropped: dict[str, int] = {}

    def _drop(self, reason: str, count: int = 1) -> None:
        if count:
            self.dropped[reason] = self.dropped.get(reason, 0) + count

    def add(self, side: int, stamp_ns: int, item: Any) -> tuple[Any, Any] | None:
        """Add ``item`` on side 0 or 1; return (side-0 item, side-1 item) when its partner is waiting."""
        mine, other = self._pending[side], self._pending[1 - side]
        if stamp_ns in mine:
            self._drop("duplicate")
            return None
        if stamp_ns not in other:
            mine[stamp_ns] = item
            if len(mine) > self.queue_size:
                del mine[min(mine)]
                self._drop("unpaired")
            return None
        partner = other.pop(stamp_ns)
        for pending in self._pending:
            old = [s for s in pending if s < stamp_ns]
            for s in old:
                del pending[s]
            self._drop("unpaired", len(old))
        return (item, partner) if side == 0 else (partner, item)


class CameraSynchronizer:
    """Thread-safe Image + CameraInfo synchronization across named cameras.

    Per camera an ExactPairer joins Image and CameraInfo; an ApproximateTimePolicy matches the pairs.
    Emitted sets carry ``(image, info)`` per camera (``None`` for a camera left out). Callbacks get
    each SyncSet after the lock is released, in emission order within one calling thread.
    """

    def __init__(
        self,
        cameras: Sequence[str],
        slop: float,
        queue_size: int = 10,
        min_cameras: int | None = None,
        camera_timeout: float | None = None,
        jump_back: float = 1.0,
        slop_periods: float = 0.0,
    ) -> None:
        self.cameras = tuple(cameras)
        if not self.cameras or len(set(self.cameras)) != len(self.cameras):
            raise MvposeError(f"sync: parameter 'cameras' must be non-empty and unique, got {list(cameras)}")
        self._index = {name: i for i, name in enumerate(self.cameras)}
        self._policy = ApproximateTimePolicy(len(self.cameras), slop, queue_size, min_cameras, camera_timeout,
                                             jump_back, slop_periods)
        self._pairers = [ExactPairer(queue_size) for _ in self.cameras]
        self._lock = threading.Lock()
        self._callbacks: list[Callable[[SyncSet], None]] = []

    def set_slop(self, slop: float) -> None:
        """Change the slop (s) at run time."""
        with self._lock:
            self._policy.set_slop(slop)

    def register_callback(self, callback: Callable[[SyncSet], None]) -> None:
        """Call ``callback(sync_set)`` for every emitted set."""
        with self._lock:
            self._callbacks.append(callback)

    def _camera(self, camera: str) -> int:
        try:
            return self._index[camera]
        except KeyError as exc:
            raise MvposeError(f"sync: unknown camera '{camera}' (known: {list(self.cameras)})") from exc

    def add_image(self, camera: str, stamp_ns: int, image: Any, now: float | None = None) -> list[SyncSet]:
        """Add an Image of ``camera``; returns (and hands to callbacks) the sets it completed."""
        return self._add(camera, 0, stamp_ns, image, now)

    def add_info(self, camera: str, stamp_ns: int, info: Any, now: float | None = None) -> list[SyncSet]:
        """Add a CameraInfo of ``camera``; returns (and hands to callbacks) the sets it completed."""
        return self._add(camera, 1, stamp_ns, info, now)

    def _add(self, camera: str, side: int, stamp_ns: int, item: Any, now: float | None) -> list[SyncSet]:
        index = self._camera(camera)
        with self._lock:
            pair = self._pairers[index].add(side, int(stamp_ns), item)
            sets = [] if pair is None else self._policy.add(index, stamp_ns, pair, now)
            callbacks = list(self._callbacks)
        return self._deliver(sets, callbacks)

    def poll(self, now: float) -> list[SyncSet]:
        """Re-check silent cameras at arrival time ``now`` (call from a timer)."""
        with self._lock:
            sets = self._policy.poll(now)
            callbacks = list(self._callbacks)
        return self._deliver(sets, callbacks)

    @staticmethod
    def _deliver(sets: list[SyncSet], callbacks: list[Callable[[SyncSet], None]]) -> list[SyncSet]:
        for sync_set in sets:
            for callback in callbacks:
                callback(sync_set)
        return sets

    def degraded(self) -> list[str]:
        """Cameras currently left out of sets because they went silent."""
        with self._lock:
            return [self.cameras[i] for i in sorted(self._policy.silent)]

    def stats(self) -> dict:
        """JSON-ready counters: sets emitted/dropped, per-camera drops by reason, last skew, degraded."""
        with self._lock:
            policy = self._policy
            dropped = {}
            for name, pairer, counts in zip(self.cameras, self._pairers, policy.dropped):
                merged = dict(counts)
                for reason, n in pairer.dropped.items():
                    merged[reason] = merged.get(reason, 0) + n
                dropped[name] = merged
            return {
                "sets_emitted": policy.sets_emitted,
                "sets_dropped": dict(policy.sets_dropped),
                "messages_dropped": dropped,
                "last_skew_s": None if policy.last_skew_ns is None else policy.last_skew_ns * 1e-9,
                "degraded": [self.cameras[i] for i in sorted(policy.silent)],
                "resets": policy.resets,
                "slop_s": policy.slop_ns * 1e-9,
            }
