"""Several people: match each view's 2D detections across views into persons.

Cost stays bounded for a room (about 6 people, 8 cameras): instead of scoring every choice of one
detection per view (``(P + 1) ** V`` combinations, 5.8 million for 6 people in 8 views), ``associate``
works on pairs of detections, as Dong et al. (CVPR 2019) do:

1. **Affinity** of two detections in two views: per joint confident in both, the distance between
   the two back-projected rays at their closest approach, converted to pixels (half the gap times
   ``f / depth`` in each view, averaged: about the reprojection error a two-view triangulation of
   that joint would have); the pair's distance is the median over shared joints (robust to one
   swapped limb). Rays that meet behind a camera, or too few shared joints, give no affinity. All
   N x N pairs of the frame's N detections are computed at once.
2. **Grouping**: greedy agglomeration over pairs, closest first; two groups merge only if they hold
   no view twice and the *average* distance over all their cross pairs stays under
   ``threshold_px``, so every member agrees with every other one (the cycle consistency that Dong
   et al. get from their convex multi-way matching) rather than through a chain.
3. **Verification**: each group of at least ``min_views`` views is triangulated (all groups in one
   batch); while a view reprojects worse than ``threshold_px`` (median over its confident joints),
   the worst such view is dropped and the group triangulated again. A group left with fewer than
   ``min_views`` views is not a person.
4. **Second chance**: a detection left over is offered to each person that lacks its view; it joins
   when it reprojects under ``threshold_px`` against the person's 3D joints.

A detection that fits nobody is left out, never mixed into a person. At most ``max_per_view``
detections per view are used (the most confident; the rest are left out), so the cost is at most
O((V * max_per_view)^2 * J) for the affinities plus a loop over the candidate pairs under the gate.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.geometry.triangulation import reprojection_errors, triangulate
from mvpose_ros.errors import MvposeError

__all__ = ["Person", "associate", "pair_distances_px", "MAX_PER_VIEW", "MIN_SHARED_JOINTS"]

#: Detections per view beyond this many are left out (the least confident first): the cost bound.
MAX_PER_VIEW = 12
#: Fewest joints confident in both detections for a pair to have an affinity at all.
MIN_SHARED_JOINTS = 3


@dataclass(frozen=True)
class Person:
    """One person across views: ``views[v]`` indexes view v's detections (-1: not seen or rejected).

    joints (J, 3) world metres from the chosen views; error_px: mean over chosen views of the median
    reprojection error of their confident joints; track: identity set by a tracker (-1 before).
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


def _most_confident(dets: list[np.ndarray], confs: list[np.ndarray], limit: int):
    """Per view, the ``limit`` detections of highest mean confidence, with their original indices."""
    kept = []
    for c in confs:
        order = np.argsort(-np.where(np.isfinite(c), c, 0.0).mean(axis=1), kind="stable")[:limit]
        kept.append(np.sort(order) if len(order) else order)
    return [d[k] for d, k in zip(dets, kept)], [c[k] for c, k in zip(confs, kept)], kept


def pair_distances_px(rays_o: np.ndarray, rays_d: np.ndarray, axis: np.ndarray, focal: np.ndarray,
                      usable: np.ndarray) -> np.ndarray:
    """(N, N) pixel-equivalent distance between every two detections (inf: no affinity).

    rays_o (N, 3) camera centre of each detection's view; rays_d (N, J, 3) unit ray per joint (NaN
    where unusable); axis (N, 3) that view's optical axis in world; focal (N,) its focal length in
    pixels; usable (N, J) joints to compare. See the module docstring, step 1.
    """
    w0 = rays_o[:, None, None, :] - rays_o[None, :, None, :]  # (N, N, 1, 3)
    d1, d2 = rays_d[:, None], rays_d[None, :]  # (N, 1, J, 3), (1, N, J, 3)
    b = np.sum(d1 * d2, axis=-1)
    dd, ee = np.sum(d1 * w0, axis=-1), np.sum(d2 * w0, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 - b * b
        s = (b * ee - dd) / denom  # along ray 1 from its camera (metres)
        t = (ee - b * dd) / denom  # along ray 2
        gap = np.linalg.norm(w0 + s[..., None] * d1 - t[..., None] * d2, axis=-1)
        z1 = s * np.sum(d1 * axis[:, None, None, :], axis=-1)
        z2 = t * np.sum(d2 * axis[None, :, None, :], axis=-1)
        px = 0.25 * gap * (focal[:, None, None] / z1 + focal[None, :, None] / z2)
    ok = usable[:, None] & usable[None, :] & (denom > 1e-9) & (z1 > 0) & (z2 > 0)
    shared = ok.sum(axis=-1)
    dist = _quiet_nanmedian(np.where(ok, px, np.nan))
    return np.where(shared >= min(MIN_SHARED_JOINTS, usable.shape[1]), dist, np.inf)


def _rays(dets: list[np.ndarray], rig: CameraRig, usable: list[np.ndarray]):
    """Per detection of all views: camera centre, unit rays (J, 3), optical axis, focal; and its view."""
    origins, dirs, axes, focals, views = [], [], [], [], []
    for v, (d, u) in enumerate(zip(dets, usable)):
        cam = rig[v]
        centre, ray = cam.rays(np.where(u[..., None], d, 0.0))
        dirs.append(np.where(u[..., None], ray, np.nan))
        origins.append(np.broadcast_to(centre, (len(d), 3)))
        axes.append(np.broadcast_to(cam.R[2], (len(d), 3)))
        focals.append(np.full(len(d), 0.5 * (cam.K[0, 0] + cam.K[1, 1])))
        views.append(np.full(len(d), v))
    cat = np.concatenate
    return cat(origins), cat(dirs), cat(axes), cat(focals), cat(views).astype(int)


def _group(dist: np.ndarray, views: np.ndarray, threshold: float) -> np.ndarray:
    """Cluster label per detection: greedy average-linkage merges, closest pair first, one detection a view."""
    label = np.arange(len(views))
    i_idx, j_idx = np.nonzero(np.triu(dist < threshold, k=1))
    for k in np.argsort(dist[i_idx, j_idx], kind="stable"):
        a, b = label[i_idx[k]], label[j_idx[k]]
        if a == b:
            continue
        in_a, in_b = label == a, label == b
        if np.intersect1d(views[in_a], views[in_b]).size:
            continue
        cross = dist[np.ix_(in_a, in_b)]
        if np.all(np.isfinite(cross)) and cross.mean() < threshold:
            label[in_b] = a
    return label


def _fit(pts: np.ndarray, wts: np.ndarray, rig: CameraRig) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate groups (G, V, J, 2); per view median reprojection error (G, V), NaN where unused."""
    joints = triangulate(np.where(wts[..., None] > 0, pts, np.nan), rig, wts)
    err = reprojection_errors(joints, pts, rig)
    per_view = _quiet_nanmedian(np.where(wts > 0, err, np.nan))
    per_view = np.where(np.isnan(per_view) & (wts > 0).any(axis=-1), np.inf, per_view)  # joints that fail
    return joints, per_view


def _verify(pts, wts, rig, threshold_px, min_views):
    """Drop each group's worst view while it reprojects above the threshold; see step 3."""
    while True:
        joints, per_view = _fit(pts, wts, rig)
        used = (wts > 0).any(axis=-1)
        bad = np.where(used, np.nan_to_num(per_view, nan=np.inf), -1.0)
        worst = np.argmax(bad, axis=1)
        drop = (bad[np.arange(len(bad)), worst] >= threshold_px) & (used.sum(axis=1) > min_views)
        if not drop.any():
            return joints, per_view, used
        wts[np.flatnonzero(drop), worst[drop]] = 0.0


def associate(detections: Sequence[np.ndarray], confidences: Sequence[np.ndarray], rig: CameraRig,
              threshold_px: float = 25.0, min_views: int = 2, min_confidence: float = 0.3,
              max_per_view: int = MAX_PER_VIEW) -> list[Person]:
    """Group one frame's per-view detections into persons (see the module docstring).

    detections[v] : (P_v, J, 2) observed pixels of view v (any order; P_v may be 0); confidences[v] :
    (P_v, J). threshold_px : pair affinity gate and per-view reprojection bound. Returns persons, most
    views first, then lowest error; ``views`` index the caller's arrays. Raises MvposeError on bad shapes.
    """
    dets, confs, J = _stack_candidates(detections, confidences, rig)
    if J == 0 or sum(len(d) for d in dets) == 0:
        return []
    dets, confs, kept = _most_confident(dets, confs, max(1, int(max_per_view)))
    V = len(rig)
    usable = [(c >= min_confidence) & np.isfinite(d).all(axis=-1) for d, c in zip(dets, confs)]
    origins, dirs, axes, focals, views = _rays(dets, rig, usable)
    local = np.concatenate([np.arange(len(d)) for d in dets])
    dist = pair_distances_px(origins, dirs, axes, focals, np.concatenate(usable))
    dist[views[:, None] == views[None, :]] = np.inf
    label = _group(dist, views, threshold_px)
    groups = [np.flatnonzero(label == g) for g in np.unique(label)]
    groups = [g for g in groups if len(g) >= min_views]
    if not groups:
        return []
    pts = np.full((len(groups), V, J, 2), np.nan)
    wts = np.zeros((len(groups), V, J))
    index = np.full((len(groups), V), -1)
    for g, members in enumerate(groups):
        for m in members:
            v, i = views[m], local[m]
            pts[g, v], wts[g, v], index[g, v] = dets[v][i], np.where(usable[v][i], confs[v][i], 0.0), i
    joints, per_view, used = _verify(pts, wts, rig, threshold_px, min_views)
    index = np.where(used, index, -1)
    good = (used.sum(axis=1) >= min_views) & np.all(np.where(used, per_view, 0.0) < threshold_px, axis=1)
    pts, wts, index, joints, per_view = pts[good], wts[good], index[good], joints[good], per_view[good]
    if len(index):
        joints, per_view, index = _second_chance(pts, wts, index, joints, per_view, dets, confs, usable, rig,
                                                 threshold_px)
    nviews = (index >= 0).sum(axis=1)
    mean_err = np.where(index >= 0, per_view, 0.0).sum(axis=1) / np.maximum(nviews, 1)
    order = np.lexsort((mean_err, -nviews))
    return [Person(tuple(int(kept[v][i]) if i >= 0 else -1 for v, i in enumerate(index[g])), joints[g],
                   float(mean_err[g])) for g in order]


def _second_chance(pts, wts, index, joints, per_view, dets, confs, usable, rig, threshold_px):
    """Offer left-over detections to persons missing their view (step 4); refit if any person grew."""
    proj = rig.project(joints)  # (V, G, J, 2)
    grew = False
    for v in range(len(rig)):
        free = np.setdiff1d(np.arange(len(dets[v])), index[:, v])
        lacking = np.flatnonzero(index[:, v] < 0)
        if not len(free) or not len(lacking):
            continue
        err = np.linalg.norm(proj[v][lacking][:, None] - dets[v][free][None], axis=-1)  # (G', F, J)
        med = _quiet_nanmedian(np.where(usable[v][free][None], err, np.nan))
        med = np.where(np.isnan(med), np.inf, med)
        while med.min() < threshold_px:
            g, f = np.unravel_index(np.argmin(med), med.shape)
            person, det = lacking[g], free[f]
            pts[person, v], index[person, v] = dets[v][det], det
            wts[person, v] = np.where(usable[v][det], confs[v][det], 0.0)
            med[g, :], med[:, f], grew = np.inf, np.inf, True
    if grew:
        joints, per_view = _fit(pts, wts, rig)
    return joints, per_view, index


def _quiet_nanmedian(values: np.ndarray) -> np.ndarray:
    """Median over the last axis ignoring NaN; all-NaN rows give NaN without a warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(values, axis=-1)
