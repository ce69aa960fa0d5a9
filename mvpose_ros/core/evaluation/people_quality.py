"""Label-free quality per tracked person (the people graph), each judged against their own detections.

A people-graph recording holds, per set, the confirmed people (ids and J joints each), per view the 2D
people the association was given (in no order, without identities) and, since people_node publishes it
(``/humans_3d/detections``), which of them each person took (``taken``). Where a set has that record it
is used as it is (exact: the detections the graph used, under no gate). For sets without it (older
recordings) each view's detections are matched to the set's people by optimal assignment
(``match_costs``: the Hungarian method) on the mean px, over the joints finite in both, between each
person's reprojection and the confident detections, as labelled or mirrored left-right, whichever is
closer (a detector's left-right swap is still that person's detection, and then counts as error); a pair
is allowed under a gate of ``gate_fraction`` of the view's larger image side. A person with no detection
(taken, or under the gate) in a view counts as not seen there (``matched_frames_per_view`` says how often
each view saw them): a person placed far from every detection shows as unmatched views, not as a large
error. Each person's own detections then go through ``assess`` (reprojection, bone-length stability,
leave-one-view-out), so another person in the same image never enters their figures.

Runs: a tracker that starts again (a looping bag: people_node's ``restarts``) gives ids from 0 again, to
other people or the same; ``runs`` (one number per set) keeps the tracks of each run apart.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mvpose_ros.core.evaluation.people_metrics import match_costs
from mvpose_ros.core.evaluation.quality import LIMB_JOINTS, assess, confident_points
from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.people.tracking import pose_distances
from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = ["GATE_FRACTION", "PERSON_KEYS", "mirror_index", "match_view", "recorded_view", "person_evidence",
           "unmatched_detections", "association_sources", "assess_person", "assess_people"]

#: Default match gate: a tenth of the larger image side (100 px at 1000 px).
GATE_FRACTION = 0.1
#: The figures of ``assess`` each person entry keeps.
PERSON_KEYS = ("reprojection_px_median", "reprojection_px_median_per_view", "bone_length_std_mm_median",
               "loo_px_median")

#: One view's 2D people of a set: ((D, J, 2) px, (D, J) confidences), or None when the view sent nothing.
ViewPeople = tuple[np.ndarray, np.ndarray] | None
#: Per set, the recorded association: (P, V) index of each person's detection per view (-1: none), or None.
Taken = Sequence[np.ndarray | None] | None


def mirror_index(skeleton: Skeleton = H36M17) -> np.ndarray:
    """(J,) joint order of ``skeleton`` with left and right swapped (``l_*`` <-> ``r_*``)."""
    names = list(skeleton.joint_names)
    swap = {"l_": "r_", "r_": "l_"}
    return np.array([names.index(swap[n[:2]] + n[2:]) if n[:2] in swap else j for j, n in enumerate(names)])


def _view_distances(poses: np.ndarray, detections: np.ndarray, confidence: np.ndarray, camera: Camera,
                    min_confidence: float, skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """(P, D) mean px between each person's reprojection and each detection, as labelled and mirrored."""
    observed = confident_points(detections, confidence, min_confidence)
    projected = camera.project(np.asarray(poses, dtype=np.float64))
    return pose_distances(projected, observed), pose_distances(projected, observed[:, mirror_index(skeleton)])


def _flipped(index: np.ndarray, straight: np.ndarray, swapped: np.ndarray) -> np.ndarray:
    """(P,) whether each person's detection ``index`` (-1: none) fits better mirrored."""
    flipped = np.zeros(len(index), dtype=bool)
    rows = np.flatnonzero(index >= 0)
    flipped[rows] = swapped[rows, index[rows]] < straight[rows, index[rows]]
    return flipped


def match_view(poses: np.ndarray, detections: np.ndarray, confidence: np.ndarray, camera: Camera,
               gate_px: float, min_confidence: float, skeleton: Skeleton = H36M17) -> tuple[np.ndarray, np.ndarray]:
    """(P,) index into ``detections`` (D, J, 2) of each person of ``poses`` (P, J, 3) in ``camera`` (-1: none
    within ``gate_px``) and (P,) whether their detection fits better with left and right swapped.

    The distance is the mean px over the joints projected and confidently detected, the smaller of the
    detection as labelled and mirrored: a detector's left-right swap (common for a person seen from behind)
    is still that person's detection; the figures then use it as labelled, so the swap shows as error.
    """
    P = len(poses)
    if P == 0 or len(detections) == 0:
        return np.full(P, -1), np.zeros(P, dtype=bool)
    straight, swapped = _view_distances(poses, detections, confidence, camera, min_confidence, skeleton)
    index = match_costs(np.minimum(straight, swapped), gate_px)
    return index, _flipped(index, straight, swapped)


def recorded_view(poses: np.ndarray, detections: np.ndarray, confidence: np.ndarray, camera: Camera,
                  index: np.ndarray, min_confidence: float, where: str,
                  skeleton: Skeleton = H36M17) -> tuple[np.ndarray, np.ndarray]:
    """``match_view``'s pair for a recorded association: ``index`` (P,) as taken (-1: none), and whether each
    taken detection fits better mirrored. Raises MvposeError naming ``where`` for an index past the detections.
    """
    index = np.asarray(index, dtype=int).ravel()
    if len(index) != len(poses) or (index >= len(detections)).any() or (index < -1).any():
        raise MvposeError(f"{where}: recorded detections {index.tolist()} for {len(poses)} people and "
                          f"{len(detections)} detections")
    if not (index >= 0).any():
        return index, np.zeros(len(index), dtype=bool)
    straight, swapped = _view_distances(poses, detections, confidence, camera, min_confidence, skeleton)
    return index, _flipped(index, straight, swapped)


def _check_set(f: int, ids: np.ndarray, poses: np.ndarray, views: Sequence[ViewPeople], V: int) -> None:
    if poses.ndim != 3 or poses.shape[-1] != 3 or len(ids) != len(poses):
        raise MvposeError(f"set {f}: {len(ids)} ids for poses of shape {poses.shape} (expected (P, J, 3))")
    if len(views) != V:
        raise MvposeError(f"set {f}: 2D people of {len(views)} views for a rig of {V}")
    for v, view in enumerate(views):
        if view is not None and (view[0].shape[1:] != (poses.shape[1], 2) or view[1].shape != view[0].shape[:2]):
            raise MvposeError(f"set {f} view {v}: 2D people of shape {view[0].shape} / {view[1].shape}, expected "
                              f"(D, {poses.shape[1]}, 2) / (D, {poses.shape[1]})")


def _matched_sets(ids, poses, people_2d, rig: CameraRig, gate_fraction: float, min_confidence: float,
                  taken: Taken = None):
    """Per set: (index, ids (P,), poses (P, J, 3), views, per view None or its (index, swapped), recorded):
    ``recorded_view`` where ``taken`` holds the set's association, else ``match_view``.
    """
    if not 0.0 < gate_fraction:
        raise MvposeError(f"the match gate must be a positive share of the image side, got {gate_fraction}")
    if not len(ids) == len(poses) == len(people_2d):
        raise MvposeError(f"{len(ids)} sets of ids, {len(poses)} of poses and {len(people_2d)} of 2D people differ")
    if taken is not None and len(taken) != len(ids):
        raise MvposeError(f"{len(taken)} sets of recorded detections for {len(ids)} sets of ids")
    gates = [gate_fraction * max(cam.width, cam.height) for cam in rig]
    for f, (set_ids, set_poses, views) in enumerate(zip(ids, poses, people_2d)):
        set_ids, set_poses = np.asarray(set_ids, dtype=int).ravel(), np.asarray(set_poses, dtype=np.float64)
        _check_set(f, set_ids, set_poses, views, len(rig))
        record = None if taken is None else taken[f]
        if record is None:
            found = [None if view is None else
                     match_view(set_poses, view[0], view[1], rig[v], gates[v], min_confidence)
                     for v, view in enumerate(views)]
        else:
            record = np.asarray(record, dtype=int)
            if record.shape != (len(set_ids), len(rig)):
                raise MvposeError(f"set {f}: recorded detections of shape {record.shape} for {len(set_ids)} people "
                                  f"and {len(rig)} views")
            found = [None if view is None else
                     recorded_view(set_poses, view[0], view[1], rig[v], record[:, v], min_confidence,
                                   f"set {f} view {v}") for v, view in enumerate(views)]
        yield f, set_ids, set_poses, views, found, record is not None


def person_evidence(ids: Sequence[np.ndarray], poses: Sequence[np.ndarray], people_2d: Sequence[Sequence[ViewPeople]],
                    rig: CameraRig, gate_fraction: float = GATE_FRACTION, min_confidence: float = 0.5,
                    taken: Taken = None, runs: Sequence[int] | None = None) -> dict:
    """Each track's frames with its own detections: {track: {frames (F_t,) set indices, poses (F_t, J, 3),
    points (F_t, V, J, 2) NaN where no detection matched, confidence (F_t, V, J), swapped (F_t, V): the
    detection fits better with left and right swapped (``match_view``)}}; keyed by (run, track) when
    ``runs`` (F,) is given.

    ``ids[f]`` (P_f,) and ``poses[f]`` (P_f, J, 3) m: set f's people; ``people_2d[f][v]``: view v's 2D people;
    ``taken[f]``: set f's recorded association (module docstring), None where it has none.
    """
    V = len(rig)
    rows: dict = {}
    for f, set_ids, set_poses, views, found, _ in _matched_sets(ids, poses, people_2d, rig, gate_fraction,
                                                                min_confidence, taken):
        J = set_poses.shape[1]
        points = np.full((len(set_ids), V, J, 2), np.nan)
        conf = np.zeros((len(set_ids), V, J))
        swapped = np.zeros((len(set_ids), V), dtype=bool)
        for v, (view, match) in enumerate(zip(views, found)):
            if view is not None:
                index, swapped[:, v] = match
                hit = index >= 0
                points[hit, v], conf[hit, v] = view[0][index[hit]], np.nan_to_num(view[1][index[hit]])
        for p, track in enumerate(set_ids.tolist()):
            key = track if runs is None else (int(runs[f]), track)
            rows.setdefault(key, []).append((f, set_poses[p], points[p], conf[p], swapped[p]))
    keys = ("frames", "poses", "points", "confidence", "swapped")
    return {track: {key: np.stack([r[k] for r in got]) for k, key in enumerate(keys)}
            for track, got in sorted(rows.items())}


def unmatched_detections(ids: Sequence[np.ndarray], poses: Sequence[np.ndarray],
                         people_2d: Sequence[Sequence[ViewPeople]], rig: CameraRig,
                         gate_fraction: float = GATE_FRACTION, min_confidence: float = 0.5,
                         taken: Taken = None) -> dict[str, int]:
    """Per view, the detections (with a confident joint) that no published person took, over all sets: people
    the graph left out (a tentative first set, a miss) or that are not people (spurious detections).
    """
    counts = np.zeros(len(rig), dtype=int)
    for _, _, _, views, found, _ in _matched_sets(ids, poses, people_2d, rig, gate_fraction, min_confidence, taken):
        for v, (view, match) in enumerate(zip(views, found)):
            if view is not None:
                index = match[0]
                real = (np.nan_to_num(view[1], nan=-1.0) >= min_confidence).any(axis=-1)
                real[index[index >= 0]] = False
                counts[v] += int(real.sum())
    return {rig[v].name: int(counts[v]) for v in range(len(rig))}


def association_sources(ids: Sequence[np.ndarray], taken: Taken = None) -> dict[str, int]:
    """How many sets were judged on the recorded association and how many on reprojection matching."""
    recorded = 0 if taken is None else sum(t is not None for t in taken)
    return {"recorded": int(recorded), "reprojection": int(len(ids) - recorded)}


def assess_person(poses: np.ndarray, points: np.ndarray, confidence: np.ndarray, rig: CameraRig,
                  joints: Sequence[int] | None = LIMB_JOINTS, min_confidence: float = 0.5) -> dict:
    """One person's figures (``PERSON_KEYS`` of ``assess``) and ``matched_frames_per_view`` (frames in which
    the view has at least one confident detection of them on ``joints``).
    """
    report = assess(poses, points, confidence, rig, joints=joints, min_confidence=min_confidence)
    sel = np.arange(points.shape[2]) if joints is None else np.asarray(joints, dtype=int)
    seen = (np.nan_to_num(np.asarray(confidence)[..., sel], nan=-1.0) >= min_confidence).any(axis=-1)  # (F, V)
    return {key: report[key] for key in PERSON_KEYS} | {
        "matched_frames_per_view": {rig[v].name: int(seen[:, v].sum()) for v in range(len(rig))}}


def assess_people(ids: Sequence[np.ndarray], poses: Sequence[np.ndarray], people_2d: Sequence[Sequence[ViewPeople]],
                  rig: CameraRig, joints: Sequence[int] | None = LIMB_JOINTS, min_confidence: float = 0.5,
                  gate_fraction: float = GATE_FRACTION, taken: Taken = None,
                  runs: Sequence[int] | None = None) -> dict:
    """``persons`` (one entry per track and run: track, run, frames, the ``PERSON_KEYS`` figures,
    matched_frames_per_view, left_right_swapped_per_view: sets whose detection fits better mirrored),
    ``persons_per_frame_median`` (people per set, over all sets given), ``people_match_gate_px``,
    ``unmatched_detections_per_view``, ``people_association_sets`` (``association_sources``) and
    ``people_runs``. ``taken`` / ``runs``: see ``person_evidence``.
    """
    runs = np.zeros(len(ids), dtype=int) if runs is None else np.asarray(runs, dtype=int)
    tracks = person_evidence(ids, poses, people_2d, rig, gate_fraction, min_confidence, taken, runs)
    persons = [{"track": int(track), "run": int(run), "frames": int(len(ev["frames"]))}
               | assess_person(ev["poses"], ev["points"], ev["confidence"], rig, joints, min_confidence)
               | {"left_right_swapped_per_view": {rig[v].name: int(ev["swapped"][:, v].sum()) for v in range(len(rig))}}
               for (run, track), ev in tracks.items()]
    counts = [len(np.asarray(i).ravel()) for i in ids]
    return {"persons": persons,
            "persons_per_frame_median": float(np.median(counts)) if counts else float("nan"),
            "people_match_gate_px": {cam.name: gate_fraction * max(cam.width, cam.height) for cam in rig},
            "unmatched_detections_per_view": unmatched_detections(ids, poses, people_2d, rig, gate_fraction,
                                                                  min_confidence, taken),
            "people_association_sets": association_sources(ids, taken),
            "people_runs": int(len(np.unique(runs))) if len(runs) else 0}
