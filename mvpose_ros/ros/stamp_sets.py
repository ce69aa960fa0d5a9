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

Cameras that are not hardware-synchronized: a set report also carries each camera's own capture stamp
(``capture_stamps_ns``). A global part named in ``sampled`` (ground truth) is not matched by stamp but
kept as a stream (``core.timing.interpolation.SampleTrack``) and sampled at each camera's capture stamp:
the set is complete once a sample at or after its newest capture stamp came, and then carries
``globals[part] = {cam: value at that camera's capture time}``. A set flushed before that (the last
frames of a stream) extrapolates up to half a sample interval; a camera still without a value is left
out of it. ``SampledPairs`` matches one stream to another the same way (a pose to the ground truth at
its stamp).
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

from mvpose_ros.core.timing.interpolation import SampleTrack

__all__ = ["StampSet", "StampAssembler", "StampPairs", "SampledPairs", "SetReport", "parse_set_report",
           "read_set_report"]


@dataclass
class StampSet:
    """The parts gathered for one stamp: ``cameras[cam][part]``, ``globals[part]``; ``created`` = monotonic s."""

    stamp_ns: int
    created: float
    cameras: dict[str, dict[str, object]] = field(default_factory=dict)
    globals: dict[str, object] = field(default_factory=dict)
    expected: tuple[str, ...] | None = None
    capture_ns: dict[str, int] = field(default_factory=dict)

    def whole(self, parts: Sequence[str]) -> list[str]:
        """Cameras that have every part in ``parts``."""
        return [cam for cam, got in self.cameras.items() if all(p in got for p in parts)]

    def captured(self, cam: str) -> int:
        """The capture stamp of ``cam``'s view (its set report's, else the set's stamp)."""
        return self.capture_ns.get(cam, self.stamp_ns)


class StampAssembler:
    """Gather parts by exact stamp and hand out complete sets in stamp order (module docstring)."""

    def __init__(self, cameras: Sequence[str], parts: Sequence[str], global_parts: Sequence[str] = (),
                 timeout: float = 0.5, camera_timeout: float = 1.0, min_cameras: int = 1,
                 max_pending: int = 30, sampled: Sequence[str] = ()) -> None:
        self.cameras, self.parts, self.global_parts = tuple(cameras), tuple(parts), tuple(global_parts)
        self.tracks = {part: SampleTrack(max(64, 8 * max_pending)) for part in sampled}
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
        if cam is None and part in self.tracks:
            self.tracks[part].add(stamp_ns, value)
            return self._ready(now)
        entry = self._set(stamp_ns, now)
        if entry is None:
            return []
        if cam is None:
            entry.globals[part] = value
        else:
            entry.cameras.setdefault(cam, {})[part] = value
        return self._ready(now)

    def expect(self, stamp_ns: int, cameras: Sequence[str], now: float,
               capture_ns: dict[str, int] | None = None) -> list[StampSet]:
        """An upstream report: the set at ``stamp_ns`` holds exactly ``cameras``, captured at ``capture_ns``."""
        self._tick(now)
        entry = self._set(stamp_ns, now, report=True)
        if entry is None:
            return []
        entry.expected = tuple(c for c in cameras if c in self.cameras)
        entry.capture_ns.update({c: int(t) for c, t in (capture_ns or {}).items() if c in self.cameras})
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
        return bool(expected) and all(c in whole for c in expected) and self._sample(entry, expected, False)

    def _sample(self, entry: StampSet, cameras: Sequence[str], final: bool) -> bool:
        """Put each sampled global at each of ``cameras``' capture stamps into the set; False while one is missing.

        Beyond either end of a track values are extrapolated up to half its interval there; before the
        flush (``final``) a set waits for a sample at or after its newest capture stamp, at the flush
        the cameras still without a value are taken out of the set.
        """
        for part, track in self.tracks.items():
            stamps = {cam: entry.captured(cam) for cam in cameras}
            if not final and not all(track.covers(t) for t in stamps.values()):
                return False
            values = {cam: track.at(t, track.edge_interval(t) / 2) for cam, t in stamps.items()}
            if not final and any(v is None for v in values.values()):
                return False
            entry.globals[part] = {cam: v for cam, v in values.items() if v is not None}
            for cam in [c for c, v in values.items() if v is None]:
                entry.cameras.pop(cam, None)
        return True

    def _flush(self, stamp_ns: int) -> StampSet | None:
        """Remove an unfinished set: emit it partial when enough cameras are whole, else count it dropped."""
        entry = self.pending.pop(stamp_ns)
        self.finished.append(stamp_ns)
        self.unreported += entry.expected is None and self.reports  # its report was lost upstream
        self._sample(entry, entry.whole(self.parts), True)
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


class SampledPairs:
    """Each value of stream ``sides[0]`` (poses) paired with stream ``sides[1]`` (ground truth) *at its stamp*.

    The second stream is a ``SampleTrack``: a pose stamped between two of its samples (at most ``max_gap`` s
    apart) pairs with their linear blend, one stamped on a sample with that sample, so cameras captured
    off the ground truth's clock still find theirs. Both streams come in stamp order: a pose waits until a
    sample at or after it arrives; one that then has no bracket (before the first sample, inside a gap) is
    ``unmatched``, as is a sample that no pose used once poses moved past it. ``waiting[side]`` maps
    stamp -> value; each side holds at most ``max_waiting``.
    """

    def __init__(self, sides: tuple[str, str] = ("pose", "gt"), max_waiting: int = 1000, max_gap: float = 1.0) -> None:
        self.sides, self.max_waiting = sides, max_waiting
        self.track = SampleTrack(max(2, max_waiting), max_gap)
        self.poses: dict[int, object] = {}
        self.used: set[int] = set()
        self.unmatched = dict.fromkeys(sides, 0)

    @property
    def waiting(self) -> dict[str, dict[int, object]]:
        return {self.sides[0]: self.poses, self.sides[1]: self.track.values}

    def add(self, side: str, stamp_ns: int, value) -> list[tuple[int, object, object, tuple[int, int]]]:
        """Offer ``value``; returns the pairs this completes: (pose stamp, pose, sample value, (t0, t1)).

        (t0, t1) are the stamps of the samples blended (equal when the pose fell on one).
        """
        if side == self.sides[0]:
            self.poses[int(stamp_ns)] = value
            if len(self.poses) > self.max_waiting:
                del self.poses[min(self.poses)]
                self.unmatched[side] += 1
        else:
            self._count_unused(self.track.add(stamp_ns, value))
        return self._resolve()

    def _count_unused(self, stamps: list[int]) -> None:
        """Samples let go: the ones no pose used are unmatched."""
        self.unmatched[self.sides[1]] += sum(s not in self.used for s in stamps)
        self.used.difference_update(stamps)

    def _resolve(self) -> list[tuple[int, object, object, tuple[int, int]]]:
        out = []
        for stamp in sorted(self.poses):
            if not self.track.covers(stamp):
                break
            out += self._match(stamp, self.poses.pop(stamp))
        return out

    def _match(self, stamp: int, pose) -> list[tuple[int, object, object, tuple[int, int]]]:
        """The pair of one pose whose stamp the track covers (or that ``finish`` lets go), or it is unmatched.

        Off either end of the track by up to half its interval there, the value is extrapolated.
        """
        value = self.track.at(stamp, self.track.edge_interval(stamp) / 2)
        if value is None:
            self.unmatched[self.sides[0]] += 1
            return []
        bracket = self.track.bracket(stamp)
        t0, t1 = (bracket.t0, bracket.t1) if bracket is not None else (self.track.oldest,) * 2 \
            if stamp < self.track.oldest else (self.track.newest,) * 2
        self.used.update((t0, t1))
        self._count_unused(self.track.forget_before(t0))  # no later pose needs an older sample
        return [(stamp, pose, value, (t0, t1))]

    def finish(self) -> list[tuple[int, object, object, tuple[int, int]]]:
        """The end of the streams: poses still waiting pair with the last samples extrapolated, or are unmatched."""
        out = []
        for stamp in sorted(self.poses):
            out += self._match(stamp, self.poses.pop(stamp))
        return out


@dataclass(frozen=True)
class SetReport:
    """A set report: the set's stamp, its cameras, and each one's capture stamp where the report gives it."""

    stamp_ns: int
    cameras: list[str]
    capture_ns: dict[str, int]


def read_set_report(data: str, topic: str) -> SetReport:
    """A set report (JSON ``{"stamp_ns": int, "cameras": [str], "capture_stamps_ns"?: {cam: int}}``).

    Raises MvposeError naming ``topic`` when the report is malformed, so callers count it and go on.
    """
    from mvpose_ros.errors import MvposeError

    try:
        report = json.loads(data)
        capture = report.get("capture_stamps_ns") or {}
        return SetReport(int(report["stamp_ns"]), [str(c) for c in report["cameras"]],
                         {str(c): int(t) for c, t in capture.items()})
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise MvposeError(f"{topic}: malformed set report ({exc!r})") from exc


def parse_set_report(data: str, topic: str) -> tuple[int, list[str]]:
    """A set report -> (stamp_ns, cameras) (``read_set_report``)."""
    report = read_set_report(data, topic)
    return report.stamp_ns, report.cameras
