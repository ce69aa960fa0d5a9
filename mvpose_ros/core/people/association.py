"""Several people: match each view's 2D detections across views, then follow each person over time.

Cross-view matching (``associate``) is exhaustive over candidate combinations, which suits the small
counts of a lab rig (a few people, a few cameras): every choice of at most one detection per view
(``(P + 1) ** V`` combinations, all triangulated at once) is scored by how well its triangulation
reprojects into the chosen views. A chosen view whose detection reprojects worse than
``threshold_px`` (median over its confident joints) makes the combination inconsistent. Persons are
then taken greedily: the consistent combination with the most views (ties: lowest error) first, its
detections removed, and so on. A view whose detection of a person fits no combination is left out
of that person (rejected), never mixed into another.

Tracking (``Tracker``) keeps an identity per person: each frame's persons are matched to the tracks
by the distance of their 3D roots to each track's last root (optimal assignment by brute force over
permutations up to 6 persons or tracks, greedy above), gated by ``max_jump`` metres; unmatched persons
open new tracks.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.geometry.triangulation import reprojection_errors, triangulate
from mvpose_ros.errors import MvposeError

__all__ = ["Person", "associate", "Tracker", "MAX_COMBINATIONS"]

#: Upper bound on ``(P + 1) ** V`` combinations scored at once (memory and time stay small).
MAX_COMBINATIONS = 20000


@dataclass(frozen=True)
class Person:
    """One person across views: ``views[v]`` indexes view v's detections (-1: not seen or rejected).

    joints (J, 3) world metres from the chosen views; error_px: mean over chosen views of the median
    reprojection error of their confident joints; track: identity set by ``Tracker`` (-1 before).
    """

    views: tuple[int, ...]
    joints: np.ndarray
    error_px: float
    track: int = -1


def _stack_candidates(detections: Sequence[np.ndarray], confidences: Sequence[np.ndarray], rig: CameraRig):
    if len(detections) != len(rig) or len(confidences) != len(rig):
        raise MvposeError(f"need one (P_v, J, 2) detection array and (P_v, J) confidences per view of the "
                          f"{len(rig)}-camera rig, got {len(detections)} and {len(confidences)}")
    dets = [np.asarray(d, dtype=np.float64).reshape(-1, *np.shape(d)[-2:]) for d in detections]
    confs = [np.asarray(c, dtype=np.float64).reshape(-1, np.shape(c)[-1]) for c in confidences]
    joints = {d.shape[1] for d in dets if d.size} | {c.shape[1] for c in confs if c.size}
    if len(joints) > 1 or any(d.shape[-1] != 2 or d.shape[0] != c.shape[0] for d, c in zip(dets, confs)):
        raise MvposeError("detections must be (P_v, J, 2) with confidences (P_v, J), one J for all views")
    return dets, confs, (joints.pop() if joints else 0)


def associate(detections: Sequence[np.ndarray], confidences: Sequence[np.ndarray], rig: CameraRig,
              threshold_px: float = 25.0, min_views: int = 2, min_confidence: float = 0.3) -> list[Person]:
    """Group one frame's per-view detections into persons (see the module docstring).

    detections[v] : (P_v, J, 2) observed pixels of view v (any order; P_v may be 0); confidences[v] :
    (P_v, J). threshold_px : a chosen view must reproject below this (median over confident joints).
    Returns persons, most views first. Raises MvposeError on bad shapes or too many combinations.
    """
    dets, confs, J = _stack_candidates(detections, confidences, rig)
    V = len(rig)
    counts = [d.shape[0] for d in dets]
    total = int(np.prod([c + 1 for c in counts]))
    if total > MAX_COMBINATIONS:
        raise MvposeError(f"{counts} detections per view give {total} combinations (> {MAX_COMBINATIONS}); "
                          f"filter detections first")
    combos = np.array(list(itertools.product(*[range(-1, c) for c in counts])), dtype=int).reshape(-1, V)
    combos = combos[(combos >= 0).sum(axis=1) >= min_views]
    if J == 0 or len(combos) == 0:
        return []
    pts = np.full((len(combos), V, J, 2), np.nan)
    wts = np.zeros((len(combos), V, J))
    for v in range(V):
        chosen = combos[:, v] >= 0
        pts[chosen, v] = dets[v][combos[chosen, v]]
        wts[chosen, v] = confs[v][combos[chosen, v]]
    usable = (wts >= min_confidence) & np.isfinite(pts).all(axis=-1)
    pts_used = np.where(usable[..., None], pts, np.nan)
    joints = triangulate(pts_used, rig, np.where(usable, wts, 0.0))  # (C, J, 3)
    err = np.where(usable, reprojection_errors(joints, pts_used, rig), np.nan)  # (C, V, J)
    with np.errstate(all="ignore"):
        per_view = np.nanmedian(np.where(usable.any(axis=-1, keepdims=True), err, np.inf), axis=-1)
    chosen = combos >= 0
    per_view = np.where(chosen, per_view, 0.0)  # (C, V)
    consistent = np.all(per_view < threshold_px, axis=1) & np.isfinite(joints).all(axis=-1).any(axis=-1)
    nviews = chosen.sum(axis=1)
    mean_err = np.where(consistent, per_view.sum(axis=1) / np.maximum(nviews, 1), np.inf)
    order = np.lexsort((mean_err, -nviews))
    persons: list[Person] = []
    taken = [set() for _ in range(V)]
    for c in order:
        if not consistent[c]:
            continue
        if any(combos[c, v] in taken[v] for v in range(V) if combos[c, v] >= 0):
            continue
        for v in range(V):
            if combos[c, v] >= 0:
                taken[v].add(int(combos[c, v]))
        persons.append(Person(tuple(int(i) for i in combos[c]), joints[c], float(mean_err[c])))
    return persons


@dataclass
class Tracker:
    """Identities over time by nearest 3D root (joint ``root``) to each track's last root.

    max_jump : metres a root may move between two frames of one track; max_age : frames a track
    survives unseen. ``update(persons)`` returns the persons with ``track`` set.
    """

    max_jump: float = 0.5
    max_age: int = 10
    root: int = 0
    _tracks: dict[int, tuple[np.ndarray, int]] = field(default_factory=dict, init=False, repr=False)
    _next: int = field(default=0, init=False, repr=False)

    def update(self, persons: Sequence[Person]) -> list[Person]:
        """Assign track ids to one frame's persons (optimal over permutations; new ids for the unmatched)."""
        roots = [_root_of(p.joints, self.root) for p in persons]
        ids = list(self._tracks)
        dist = np.full((len(persons), len(ids)), np.inf)
        for p, r in enumerate(roots):
            for t, tid in enumerate(ids):
                d = float(np.linalg.norm(r - self._tracks[tid][0]))
                dist[p, t] = d if np.isfinite(d) and d <= self.max_jump else np.inf
        matched = _assign(dist)
        out = []
        for p, person in enumerate(persons):
            if p in matched:
                track = ids[matched[p]]
            else:
                track, self._next = self._next, self._next + 1
            out.append(Person(person.views, person.joints, person.error_px, track))
        seen = {o.track for o in out}
        for o, r in zip(out, roots):
            self._tracks[o.track] = (r, 0)
        for t in list(self._tracks):
            if t not in seen:
                r, age = self._tracks[t]
                if age + 1 > self.max_age:
                    del self._tracks[t]
                else:
                    self._tracks[t] = (r, age + 1)
        return out


#: Above this many persons or tracks the assignment is greedy (closest pair first) instead of exhaustive.
_EXHAUSTIVE_MAX = 6


def _assign(dist: np.ndarray) -> dict[int, int]:
    """Person -> track index maximising the number of finite-distance matches, then minimising their sum."""
    P, T = dist.shape
    if P > _EXHAUSTIVE_MAX or T > _EXHAUSTIVE_MAX:
        matched: dict[int, int] = {}
        for flat in np.argsort(dist, axis=None):
            p, t = divmod(int(flat), T)
            if np.isfinite(dist[p, t]) and p not in matched and t not in matched.values():
                matched[p] = t
        return matched
    best: tuple[int, float, dict[int, int]] = (0, 0.0, {})
    k = min(P, T)
    for people in itertools.combinations(range(P), k):
        for tracks in itertools.permutations(range(T), k):
            pairs = {p: t for p, t in zip(people, tracks) if np.isfinite(dist[p, t])}
            cost = float(sum(dist[p, t] for p, t in pairs.items()))
            if (len(pairs), -cost) > (best[0], -best[1]):
                best = (len(pairs), cost, pairs)
    return best[2]


def _root_of(joints: np.ndarray, root: int) -> np.ndarray:
    """The root joint, or the mean of the finite joints when the root is missing."""
    joints = np.asarray(joints, dtype=np.float64)
    if np.isfinite(joints[root]).all():
        return joints[root]
    finite = joints[np.isfinite(joints).all(axis=1)]
    return finite.mean(axis=0) if len(finite) else np.full(3, np.nan)
