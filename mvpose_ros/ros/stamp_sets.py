"""Exact-stamp assembly of per-camera messages into sets (no rclpy: plain Python, testable alone).

Each camera contributes several parts per stamp (e.g. ``image`` + ``info``); a set may also need
global parts (e.g. ground truth). A set is complete when every *expected* camera has all its parts:
the cameras listed by an upstream set report for that stamp (``expect``; once one report came, every
set waits for its own), else every camera not ``lagging`` (newest stamp within ``camera_timeout`` of
the newest stamp of any camera). ``degraded`` (for status) lists the cameras silent for more than
``camera_timeout`` s of wall time. Sets never completed are flushed after ``timeout`` seconds:
emitted partial when at least ``min_cameras`` cameras are whole (and the globals are there), else
dropped and counted. Memory is bounded by ``max_pending`` stamps (the oldest goes first). A report
arriving after newer sets went out, for a set never seen, is counted ``late_report`` (a set lost);
``late`` counts late parts (messages) of sets already out; ``unreported`` the sets flushed (partial or
dropped) without their report once reports come (their report was lost upstream).
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

__all__ = ["StampSet", "StampAssembler", "StampPairs", "parse_set_report"]


@dataclass
class StampSet:
    """The parts gathered for one stamp: ``cameras[cam][part]``, ``globals[part]``; ``created`` = monotonic s."""

    stamp_ns: int
    created: float
    cameras: dict[str, dict[str, object]] = field(default_factory=dict)
    globals: dict[str, object] = field(default_factory=dict)
    expected: tuple[str, ...] | None = None

    def whole(self, parts: Sequence[str]) -> list[str]:
        """Cameras that have every part in ``parts``."""
        return [cam for cam, got in self.cameras.items() if all(p in got for p in parts)]


class StampAssembler:
    """Gather parts by exact stamp and hand out complete sets in stamp order (module docstring)."""

    def __init__(self, cameras: Sequence[str], parts: Sequence[str], global_parts: Sequence[str] = (),
                 timeout: float = 0.5, camera_timeout: float = 1.0, min_cameras: int = 1,
                 max_pending: int = 30) -> None:
        self.cameras, self.parts, self.global_parts = tuple(cameras), tuple(parts), tuple(global_parts)
        self.timeout, self.camera_timeout = timeout, camera_timeout
        self.min_cameras, self.max_pending = min_cameras, max_pending
        self.pending: dict[int, StampSet] = {}
        self.last_seen: dict[str, float] = {}
        self.last_stamp: dict[str, int] = {}
        self.emitted = 0
        self.partial = 0
        self.unreported = 0
        self.created = 0  # sets begun: each ends emitted, dropped (counted) or still pending
        self.dropped: dict[str, int] = {}
        self.last_emitted_ns: int | None = None
        self.started: float | None = None
        self.reports = False  # once upstream reports sets, every set waits for its report
        self.last_call: float | None = None
        self.resumed = -float("inf")
        self.finished: deque[int] = deque(maxlen=4 * max_pending)  # stamps of the latest sets emitted or dropped

    def _tick(self, now: float) -> None:
        """Note a call; after a gap (the consumer stalled, e.g. a slow estimate) pending sets get a new grace."""
        if self.last_call is not None and now - self.last_call > self.timeout / 2:
            self.resumed = now
        self.last_call = now

    def _set(self, stamp_ns: int, now: float, report: bool = False) -> StampSet | None:
        self.started = now if self.started is None else self.started
        if self.last_emitted_ns is not None and stamp_ns <= self.last_emitted_ns:
            if self.last_emitted_ns - stamp_ns < 1_000_000_000:  # late part of a set already out
                self.reports |= report
                if not report:
                    self._drop("late")
                elif stamp_ns not in self.finished:  # a set never seen, reported after newer ones went out
                    self._drop("late_report")
                return None
            self.last_emitted_ns = None  # a stamp far back: a restarted source
        entry = self.pending.get(stamp_ns)
        if entry is None:
            entry = self.pending[stamp_ns] = StampSet(stamp_ns, now)
            self.created += 1
        return entry

    def _drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def add(self, stamp_ns: int, cam: str | None, part: str, value: object, now: float) -> list[StampSet]:
        """Add one part (``cam`` None for a global part); return the sets this completes, oldest first."""
        self._tick(now)
        if cam is not None:
            self.last_seen[cam] = now  # a late part still shows the camera is alive
            self.last_stamp[cam] = max(stamp_ns, self.last_stamp.get(cam, stamp_ns))
        entry = self._set(stamp_ns, now)
        if entry is None:
            return []
        if cam is None:
            entry.globals[part] = value
        else:
            entry.cameras.setdefault(cam, {})[part] = value
        return self._ready(now)

    def expect(self, stamp_ns: int, cameras: Sequence[str], now: float) -> list[StampSet]:
        """An upstream report: the set at ``stamp_ns`` holds exactly ``cameras``."""
        self._tick(now)
        entry = self._set(stamp_ns, now, report=True)
        if entry is None:
            return []
        entry.expected = tuple(c for c in cameras if c in self.cameras)
        self.reports = True
        return self._ready(now)

    def degraded(self, now: float) -> list[str]:
        """Cameras silent for more than ``camera_timeout`` s (a camera never seen: since the first part came)."""
        start = now if self.started is None else self.started
        return [c for c in self.cameras if now - self.last_seen.get(c, start) > self.camera_timeout]

    def lagging(self) -> list[str]:
        """Cameras whose newest stamp is more than ``camera_timeout`` behind the newest of any camera.

        Judged in stamp time, so a consumer that stalls (slow first estimate, busy host) does not
        mistake queued cameras for dead ones; a camera never seen lags once others are that far on.
        """
        if not self.last_stamp:
            return []
        newest = max(self.last_stamp.values())
        first = min(self.last_stamp.values())
        limit = round(self.camera_timeout * 1e9)
        return [c for c in self.cameras if newest - self.last_stamp.get(c, first) > limit]

    def _complete(self, entry: StampSet, now: float) -> bool:
        if any(p not in entry.globals for p in self.global_parts):
            return False
        if entry.expected is not None:
            expected = entry.expected
        elif self.reports:
            return False
        else:
            behind = set(self.lagging())
            expected = tuple(c for c in self.cameras if c not in behind)
        whole = entry.whole(self.parts)
        return bool(expected) and all(c in whole for c in expected)

    def _flush(self, stamp_ns: int) -> StampSet | None:
        """Remove an unfinished set: emit it partial when enough cameras are whole, else count it dropped."""
        entry = self.pending.pop(stamp_ns)
        self.finished.append(stamp_ns)
        self.unreported += entry.expected is None and self.reports  # its report was lost upstream
        ok = len(entry.whole(self.parts)) >= self.min_cameras and all(p in entry.globals for p in self.global_parts)
        if not ok:
            self._drop("incomplete")
            return None
        self.partial += 1
        return self._emit(entry)

    def _emit(self, entry: StampSet) -> StampSet:
        self.emitted += 1
        self.finished.append(entry.stamp_ns)
        self.last_emitted_ns = entry.stamp_ns
        return entry

    def _stale(self, entry: StampSet, now: float) -> bool:
        return now - max(entry.created, self.resumed) > self.timeout or len(self.pending) > self.max_pending

    def _ready(self, now: float) -> list[StampSet]:
        """Sets in stamp order: a complete one waits behind an older unfinished one until it is done or stale."""
        out = []
        while self.pending:
            oldest = min(self.pending)
            entry = self.pending[oldest]
            if self._complete(entry, now):
                out.append(self._emit(self.pending.pop(oldest)))
            elif self._stale(entry, now):
                flushed = self._flush(oldest)
                out += [flushed] if flushed is not None else []
            else:
                break
        return out

    def poll(self, now: float) -> list[StampSet]:
        """Flush sets older than ``timeout`` (or beyond ``max_pending``); return the sets this releases.

        Age counts from the set's first part, or from the end of a stall (no call for ``timeout / 2``
        s) when later: the parts queued during the stall come in before the set is given up.
        """
        self._tick(now)
        return self._ready(now)

    def stats(self) -> dict:
        """JSON-ready counters."""
        return {"sets_emitted": self.emitted, "sets_partial": self.partial, "sets_dropped": dict(self.dropped),
                "pending": len(self.pending)}


class StampPairs:
    """Two streams paired by exact stamp, each waiting side bounded (an absent partner stream is counted).

    Both streams arrive in stamp order, so once a stamp pairs, anything older still waiting on either side
    never will: it is counted in ``unmatched`` and let go. ``waiting[side]`` maps stamp -> value.
    """

    def __init__(self, sides: tuple[str, str], max_waiting: int = 1000) -> None:
        self.sides, self.max_waiting = sides, max_waiting
        self.waiting: dict[str, dict[int, object]] = {side: {} for side in sides}
        self.unmatched = dict.fromkeys(sides, 0)

    def add(self, side: str, stamp_ns: int, value) -> tuple[object, object] | None:
        """Offer ``value``; returns (first side's value, second side's value) when ``stamp_ns`` pairs."""
        other = self.sides[1] if side == self.sides[0] else self.sides[0]
        if stamp_ns not in self.waiting[other]:
            self.waiting[side][stamp_ns] = value
            if len(self.waiting[side]) > self.max_waiting:  # the oldest goes first
                del self.waiting[side][min(self.waiting[side])]
                self.unmatched[side] += 1
            return None
        partner = self.waiting[other].pop(stamp_ns)
        for s in self.sides:
            stale = [k for k in self.waiting[s] if k < stamp_ns]
            self.unmatched[s] += len(stale)
            for k in stale:
                del self.waiting[s][k]
        return (value, partner) if side == self.sides[0] else (partner, value)


def parse_set_report(data: str, topic: str) -> tuple[int, list[str]]:
    """A set report (JSON ``{"stamp_ns": int, "cameras": [str]}``) -> (stamp_ns, cameras).

    Raises MvposeError naming ``topic`` when the report is malformed, so callers count it and go on.
    """
    from mvpose_ros.errors import MvposeError

    try:
        report = json.loads(data)
        return int(report["stamp_ns"]), [str(c) for c in report["cameras"]]
    except (ValueError, TypeError, KeyError) as exc:
        raise MvposeError(f"{topic}: malformed set report ({exc!r})") from exc
