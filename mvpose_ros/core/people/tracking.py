"""Several people over time: stable identities for the per-set 3D poses.

Each set's poses are matched to the live tracks by the mean 3D distance over shared joints between
a pose and the track's prediction (its last pose moved at its body velocity, for at most
``max_prediction_s``). The match is the minimum-cost assignment (``assign``: Hungarian method,
exact, O(n^3) for n = people + tracks, a few microseconds of numpy per row at room sizes; a greedy
closest-first choice can steal the better partner of a second pair when two people pass close),
gated: a pair farther than ``gate_m + gate_growth_mps * unseen seconds`` never matches, so a person
who was not seen for a while may be found farther away.

A track lives ``max_unseen_s`` without a measurement (default 2 s: more than the 1 s a person may
be hidden or out of the views), so the same person gets the same identity back. A new pose opens
a tentative track; it gets its public id (0, 1, 2, ... in order of confirmation) after ``min_hits``
measurements, and is dropped if unseen for ``tentative_unseen_s`` before that, so a one-set ghost
from a bad association uses no id. A lost track (unseen longer than ``tentative_unseen_s``) is taken
back only by two consistent measurements in consecutive sets (the first one comes out with id -1):
a one-set ghost near where a hidden person was cannot move their track away from them.
Times are seconds (SI).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from mvpose_ros.core.people.association import Person
from mvpose_ros.core.people.sections import from_section
from mvpose_ros.errors import MvposeError

__all__ = ["TrackerConfig", "Track", "Tracker", "assign", "pose_distances", "track_persons"]

#: Finite stand-in for a forbidden pair in the assignment (metres; far above any gate).
_FORBIDDEN = 1.0e6


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker parameters; a graph.yaml ``people_tracker:`` section fills them by these key names (m, s).

    gate_m : farthest mean joint distance (m) from a track's prediction for a match, when just seen.
    gate_growth_mps : the gate widens by this many metres per second the track was unseen.
    max_unseen_s : a confirmed track is kept this long without a measurement.
    tentative_unseen_s : a track not yet confirmed is dropped after this long unseen.
    min_hits : measurements before a track gets its public id.
    max_prediction_s : the constant-velocity prediction stops after this long unseen.
    velocity_blend : weight of the newest body velocity measurement (0..1; 1 = no smoothing).
    """

    gate_m: float = 0.5
    gate_growth_mps: float = 1.0
    max_unseen_s: float = 2.0
    tentative_unseen_s: float = 0.25
    min_hits: int = 2
    max_prediction_s: float = 0.5
    velocity_blend: float = 0.5

    def __post_init__(self) -> None:
        for name in ("gate_m", "gate_growth_mps", "max_unseen_s", "tentative_unseen_s", "max_prediction_s"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise MvposeError(f"tracker parameter '{name}' must be a finite number >= 0, got {value!r}")
        if not isinstance(self.min_hits, int) or self.min_hits < 1:
            raise MvposeError(f"tracker parameter 'min_hits' must be an integer >= 1, got {self.min_hits!r}")
        if not isinstance(self.velocity_blend, (int, float)) or not 0.0 < self.velocity_blend <= 1.0:
            raise MvposeError(f"tracker parameter 'velocity_blend' must be in (0, 1], got {self.velocity_blend!r}")

    @classmethod
    def from_mapping(cls, section: dict | None) -> TrackerConfig:
        """From a graph.yaml ``people_tracker:`` section (unknown keys are an error naming them)."""
        return from_section(cls, section, "people_tracker")


@dataclass
class Track:
    """One person followed over time: public id (-1 while tentative), times in seconds, last pose (J, 3) m."""

    key: int
    id: int
    first_s: float
    last_s: float
    pose: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hits: int = 1
    pending: tuple[float, np.ndarray] | None = None  # a lost track's first measurement back, unconfirmed

    def predicted(self, stamp_s: float, horizon_s: float) -> np.ndarray:
        """The last pose moved at the body velocity for the unseen time (at most ``horizon_s``)."""
        return self.pose + self.velocity * min(max(stamp_s - self.last_s, 0.0), horizon_s)


def assign(cost: np.ndarray) -> np.ndarray:
    """Column of each row in the minimum-cost perfect matching of a square finite matrix.

    The Hungarian method with potentials and shortest augmenting paths (Kuhn-Munkres, O(n^3)); each
    step updates all columns at once.
    """
    cost = np.asarray(cost, dtype=np.float64)
    n = cost.shape[0]
    if cost.ndim != 2 or cost.shape[1] != n or not np.isfinite(cost).all():
        raise MvposeError(f"assign: needs a square finite cost matrix, got shape {cost.shape}")
    u, v = np.zeros(n + 1), np.zeros(n + 1)
    row_of = np.zeros(n + 1, dtype=int)  # row (1-based) holding column j; 0: free; column 0 is the root
    way = np.zeros(n + 1, dtype=int)
    for i in range(1, n + 1):
        row_of[0], j0 = i, 0
        minv = np.full(n + 1, np.inf)
        used = np.zeros(n + 1, dtype=bool)
        while True:
            used[j0] = True
            reduced = cost[row_of[j0] - 1] - u[row_of[j0]] - v[1:]
            free = ~used[1:]
            better = free & (reduced < minv[1:])
            minv[1:][better] = reduced[better]
            way[1:][better] = j0
            candidates = np.where(free, minv[1:], np.inf)
            j1 = int(np.argmin(candidates)) + 1
            delta = candidates[j1 - 1]
            u[row_of[used]] += delta
            v[used] -= delta
            minv[1:][free] -= delta
            j0 = j1
            if row_of[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            row_of[j0] = row_of[j1]
            j0 = j1
    column = np.empty(n, dtype=int)
    column[row_of[1:] - 1] = np.arange(n)
    return column


def pose_distances(poses: np.ndarray, others: np.ndarray) -> np.ndarray:
    """(P, T) mean distance (m) over joints finite in both of poses (P, J, 3) and others (T, J, 3); inf if none."""
    gap = np.linalg.norm(poses[:, None] - others[None], axis=-1)  # (P, T, J)
    ok = np.isfinite(gap)
    count = ok.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(ok, gap, 0.0).sum(axis=-1) / count
    return np.where(count > 0, mean, np.inf)


def _body_centre(pose: np.ndarray, other: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of the joints finite in both poses, for each (for a velocity not fooled by missing joints)."""
    ok = np.isfinite(pose).all(axis=-1) & np.isfinite(other).all(axis=-1)
    if not ok.any():
        return np.full(3, np.nan), np.full(3, np.nan)
    return pose[ok].mean(axis=0), other[ok].mean(axis=0)


class Tracker:
    """Stable identities for each set's 3D poses (see the module docstring)."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self._tracks: list[Track] = []
        self._next_key = 0
        self._next_id = 0
        self._last_stamp = -np.inf
        self._previous_stamp = -np.inf

    @property
    def tracks(self) -> list[Track]:
        """The live tracks (confirmed and tentative)."""
        return list(self._tracks)

    def longest(self) -> int:
        """Id of the confirmed track followed longest among those seen at the last stamp (-1: none)."""
        seen = [t for t in self._tracks if t.id >= 0 and t.last_s == self._last_stamp]
        return min(seen, key=lambda t: (t.first_s, t.id)).id if seen else -1

    def update(self, stamp_s: float, poses: np.ndarray) -> np.ndarray:
        """Ids (P,) of one set's poses (P, J, 3) metres at ``stamp_s`` seconds; -1 for a tentative track.

        Raises MvposeError for a stamp before the previous one or a malformed pose array.
        """
        stamp_s = float(stamp_s)
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[-1] != 3:
            raise MvposeError(f"tracker: poses must be (P, J, 3) metres, got shape {poses.shape}")
        if not np.isfinite(stamp_s) or stamp_s < self._last_stamp:
            raise MvposeError(f"tracker: stamp {stamp_s} s is not after the previous {self._last_stamp} s")
        self._previous_stamp, self._last_stamp = self._last_stamp, stamp_s
        cfg = self.config
        self._tracks = [t for t in self._tracks if stamp_s - t.last_s <= self._lifetime(t)]
        match = self._match(stamp_s, poses)
        ids = np.full(len(poses), -1)
        for p, pose in enumerate(poses):
            if match[p] < 0:
                self._tracks.append(Track(self._next_key, -1, stamp_s, stamp_s, pose.copy()))
                self._next_key += 1
                track = self._tracks[-1]
            else:
                track = self._tracks[match[p]]
                if not self._reacquire(track, stamp_s, pose):
                    continue
            if track.id < 0 and track.hits >= cfg.min_hits:
                track.id, self._next_id = self._next_id, self._next_id + 1
            ids[p] = track.id
        return ids

    def _reacquire(self, track: Track, stamp_s: float, pose: np.ndarray) -> bool:
        """Measure ``track``; a lost one (unseen over ``tentative_unseen_s``) only with two consistent sets in a row.

        Returns whether the track took the measurement (False: held as its pending first set back).
        """
        cfg = self.config
        if track.id < 0 or stamp_s - track.last_s <= cfg.tentative_unseen_s:
            self._measure(track, stamp_s, pose)
            return True
        pending, track.pending = track.pending, (stamp_s, pose.copy())
        if pending is None or pending[0] != self._previous_stamp:
            return False
        if pose_distances(pose[None], pending[1][None])[0, 0] > cfg.gate_m:
            return False
        self._measure(track, *pending)
        self._measure(track, stamp_s, pose)
        track.pending = None
        return True

    def _lifetime(self, track: Track) -> float:
        return self.config.max_unseen_s if track.id >= 0 else self.config.tentative_unseen_s

    def _match(self, stamp_s: float, poses: np.ndarray) -> np.ndarray:
        """Index into ``self._tracks`` per pose (-1: none) by gated minimum-cost assignment."""
        P, T, cfg = len(poses), len(self._tracks), self.config
        if P == 0 or T == 0:
            return np.full(P, -1)
        predicted = np.stack([t.predicted(stamp_s, cfg.max_prediction_s) for t in self._tracks])
        gates = np.array([cfg.gate_m + cfg.gate_growth_mps * (stamp_s - t.last_s) for t in self._tracks])
        dist = pose_distances(poses, predicted)
        allowed = dist <= gates[None]
        unmatched = float(gates.max())  # per side: any allowed pair (d <= gate) beats leaving both alone
        cost = np.full((P + T, T + P), _FORBIDDEN)
        cost[:P, :T] = np.where(allowed, dist, _FORBIDDEN)
        cost[np.arange(P), T + np.arange(P)] = unmatched
        cost[P + np.arange(T), np.arange(T)] = unmatched
        cost[P:, T:] = 0.0
        column = assign(cost)[:P]
        ok = (column < T) & allowed[np.arange(P), np.minimum(column, T - 1)]
        return np.where(ok, column, -1)

    def _measure(self, track: Track, stamp_s: float, pose: np.ndarray) -> None:
        dt = stamp_s - track.last_s
        new_centre, old_centre = _body_centre(pose, track.pose)
        if dt > 0 and np.isfinite(new_centre).all():
            blend = self.config.velocity_blend
            track.velocity = blend * (new_centre - old_centre) / dt + (1.0 - blend) * track.velocity
        track.pose = np.where(np.isfinite(pose), pose, track.predicted(stamp_s, self.config.max_prediction_s))
        track.last_s, track.hits = stamp_s, track.hits + 1


def track_persons(tracker: Tracker, stamp_s: float, persons: Sequence[Person]) -> list[Person]:
    """``persons`` with ``track`` set from ``tracker.update`` (tentative ones keep -1)."""
    if not persons:
        tracker.update(stamp_s, np.zeros((0, 0, 3)))
        return []
    ids = tracker.update(stamp_s, np.stack([p.joints for p in persons]))
    return [replace(p, track=int(i)) for p, i in zip(persons, ids)]
