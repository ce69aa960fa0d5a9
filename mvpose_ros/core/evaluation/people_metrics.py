"""Scores of a run with several people against everyone's ground truth: matched MPJPE, id switches, misses.

Per frame the estimated people are matched to the ground-truth people by optimal assignment on the
mean joint distance (``core.people.tracking.assign``, the Hungarian method), a pair allowed only
under ``gate_m``. A ground-truth person left unmatched is a missed person-frame, an estimate left
unmatched a false person-frame. An id switch is a ground-truth person matched to another id than the
one it was last matched to (a miss in between does not reset it: a track coming back with a new id
counts). MPJPE is over the joints finite in both, per ground-truth person and over all matched
person-frames.
"""

from __future__ import annotations

import numpy as np

from mvpose_ros.core.people.tracking import assign, pose_distances
from mvpose_ros.errors import MvposeError

__all__ = ["match_people", "match_costs", "PeopleScore"]

#: Finite stand-in for a forbidden pair in the assignment (metres).
_FORBIDDEN = 1.0e6


def match_people(truth: np.ndarray, estimates: np.ndarray, gate_m: float) -> np.ndarray:
    """Index into ``estimates`` (P, J, 3) of each ground-truth person (G, J, 3) (-1: none within ``gate_m``)."""
    if len(truth) == 0 or len(estimates) == 0:
        return np.full(len(truth), -1)
    return match_costs(pose_distances(truth, estimates), gate_m)


def match_costs(dist: np.ndarray, gate_m: float) -> np.ndarray:
    """Column of each row of a (G, P) distance matrix (inf allowed) in the optimal assignment; -1: none under
    ``gate_m`` (leaving a row or column alone costs the gate).
    """
    dist = np.asarray(dist, dtype=np.float64)
    G, P = dist.shape
    if G == 0 or P == 0:
        return np.full(G, -1)
    allowed = dist <= gate_m
    cost = np.full((G + P, P + G), _FORBIDDEN)
    cost[:G, :P] = np.where(allowed, dist, _FORBIDDEN)
    cost[np.arange(G), P + np.arange(G)] = gate_m  # leaving one alone costs the gate: a match under it wins
    cost[G + np.arange(P), np.arange(P)] = gate_m
    cost[G:, P:] = 0.0
    column = assign(cost)[:G]
    ok = (column < P) & allowed[np.arange(G), np.minimum(column, P - 1)]
    return np.where(ok, column, -1)


class PeopleScore:
    """Accumulates frames of (ground truth of everyone, estimates with ids); ``summary`` gives the scores."""

    def __init__(self, gate_m: float = 0.5) -> None:
        if not np.isfinite(gate_m) or gate_m <= 0:
            raise MvposeError(f"people score: gate_m must be a positive number of metres, got {gate_m!r}")
        self.gate_m = float(gate_m)
        self.frames = 0
        self._errors: dict[int, list[float]] = {}
        self._last_id: dict[int, int] = {}
        self.id_switches = self.missed = self.false = self.truth_frames = 0

    def add(self, truth: np.ndarray, estimates: np.ndarray, ids: np.ndarray) -> None:
        """One frame: ``truth`` (G, J, 3) m (person k keeps index k over frames; an all-NaN person is absent),
        ``estimates`` (P, J, 3) m with their track ``ids`` (P,).
        """
        truth = np.asarray(truth, dtype=np.float64)
        estimates = np.asarray(estimates, dtype=np.float64).reshape(-1, *truth.shape[1:])
        ids = np.asarray(ids, dtype=int).reshape(-1)
        if len(ids) != len(estimates):
            raise MvposeError(f"people score: {len(ids)} ids for {len(estimates)} estimated people")
        present = np.flatnonzero(np.isfinite(truth).all(axis=-1).any(axis=-1))
        match = match_people(truth[present], estimates, self.gate_m)
        self.frames += 1
        self.truth_frames += len(present)
        self.missed += int((match < 0).sum())
        self.false += len(estimates) - int((match >= 0).sum())
        for person, m in zip(present.tolist(), match.tolist()):
            self._errors.setdefault(person, [])
            if m < 0:
                continue
            gap = np.linalg.norm(truth[person] - estimates[m], axis=-1)
            self._errors[person].append(float(np.nanmean(gap)) * 1000.0)
            last = self._last_id.get(person)
            if last is not None and ids[m] != last:
                self.id_switches += 1
            self._last_id[person] = int(ids[m])

    def summary(self) -> dict:
        """``persons_gt``, ``persons_mpjpe_mm`` (per ground-truth person, None if never matched), ``mpjpe_mm``
        (all matched person-frames), ``id_switches``, ``missed_person_frames``, ``false_person_frames`` and
        their shares of the ground-truth person-frames, ``frames``.
        """
        people = sorted(self._errors)
        matched = [e for p in people for e in self._errors[p]]
        share = (lambda n: n / self.truth_frames) if self.truth_frames else (lambda n: None)
        return {
            "persons_gt": len(people),
            "persons_mpjpe_mm": [float(np.mean(self._errors[p])) if self._errors[p] else None for p in people],
            "persons_matched_frames": [len(self._errors[p]) for p in people],
            "mpjpe_mm": float(np.mean(matched)) if matched else None,
            "id_switches": self.id_switches,
            "missed_person_frames": self.missed, "false_person_frames": self.false,
            "missed_person_share": share(self.missed), "false_person_share": share(self.false),
            "person_frames_gt": self.truth_frames, "frames": self.frames, "gate_m": self.gate_m,
        }
