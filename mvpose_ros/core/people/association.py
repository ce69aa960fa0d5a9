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
   ``min_views`` views is not a person, nor is one that fewer than ``min_support`` of the views it
   falls in have detected: two views can agree by chance (a point on each other's epipolar lines;
   spurious detections of a person-like shape do), more rarely many.
4. **Second chance**: a detection left over is offered to each person that lacks its view; it joins
   when it reprojects under ``threshold_px`` against the person's 3D joints.

A detection that fits nobody is left out, never mixed into a person. At most ``max_per_view``
detections per view are used (the most confident; the rest are left out), so the cost is at most
O((V * max_per_view)^2 * J) for the affinities plus a loop over the candidate pairs under the gate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.geometry.triangulation import triangulate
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
    d = np.nan_to_num(np.transpose(rays_d, (1, 0, 2)))  # (J, N, 3); unusable joints masked below
    b = np.einsum("jnc,jmc->jnm", d, d)  # cosines between every two rays of a joint
    proj_own = np.einsum("jnc,nc->jn", d, rays_o)  # d_n . o_n
    proj_other = np.einsum("jnc,mc->jnm", d, rays_o)  # d_n . o_m
    dd = proj_own[:, :, None] - proj_other  # d1 . (o1 - o2)
    ee = np.transpose(proj_other, (0, 2, 1)) - proj_own[:, None, :]  # d2 . (o1 - o2)
    w2 = np.sum((rays_o[:, None] - rays_o[None]) ** 2, axis=-1)[None]  # |o1 - o2|^2
    depth_scale = np.einsum("jnc,nc->jn", d, axis)  # cosine of each ray with its optical axis
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 - b * b
        s = (b * ee - dd) / denom  # along ray 1 from its camera (metres)
        t = (ee - b * dd) / denom  # along ray 2
        gap = np.sqrt(np.maximum(w2 + s * s + t * t + 2 * s * dd - 2 * t * ee - 2 * s * t * b, 0.0))
        z1, z2 = s * depth_scale[:, :, None], t * depth_scale[:, None, :]
        px = 0.25 * gap * (focal[None, :, None] / z1 + focal[None, None, :] / z2)
    ok = (usable.T[:, :, None] & usable.T[:, None, :]) & (denom > 1e-9) & (z1 > 0) & (z2 > 0)  # (J, N, N)
    shared = ok.sum(axis=0)
    px = np.moveaxis(px, 0, -1)
    ok = np.moveaxis(ok, 0, -1)
    dist = _quiet_nanmedian(np.where(ok, px, np.nan))
    return np.where(shared >= min(MIN_SHARED_JOINTS, usable.shape[1]), dist, np.inf)


def _rays(dets: list[np.ndarray], rig: CameraRig, usable: list[np.ndarray]):
    """Per detection of all views: camera centre, unit rays (J, 3), optical axis, focal; and its view.

    All views are undistorted in one call (detections padded to the most any view has).
    """
    V, J = len(rig), dets[0].shape[1]
    counts = np.array([len(d) for d in dets])
    padded = np.zeros((V, counts.max(), J, 2))
    for v, (d, u) in enumerate(zip(dets, usable)):
        padded[v, :len(d)] = np.where(u[..., None], d, 0.0)
    pixels = rig.undistort_points(padded)  # (V, K, J, 2) ideal pinhole
    K_inv = np.linalg.inv(np.stack([cam.K for cam in rig]))  # (V, 3, 3)
    R = np.stack([cam.R for cam in rig])
    homog = np.concatenate([pixels, np.ones(pixels.shape[:-1] + (1,))], axis=-1)
    world = np.einsum("vab,vkjb->vkja", np.transpose(R, (0, 2, 1)) @ K_inv, homog)
    world /= np.linalg.norm(world, axis=-1, keepdims=True)
    views = np.repeat(np.arange(V), counts)
    slot = np.concatenate([np.arange(c) for c in counts])
    dirs = np.where(np.concatenate(usable)[..., None], world[views, slot], np.nan)
    centres = np.stack([cam.center for cam in rig])
    focal = np.array([0.5 * (cam.K[0, 0] + cam.K[1, 1]) for cam in rig])
    return centres[views], dirs, R[views, 2], focal[views], views


def _group(dist: np.ndarray, views: np.ndarray, threshold: float) -> np.ndarray:
    """Cluster label per detection: greedy average-linkage merges, closest pair first, one detection a view.

    Cluster-level sums of cross distances, counts of failed pairs and view bitmasks are kept up to
    date per merge (O(N) each), so each candidate pair is checked in O(1).
    """
    N = len(views)
    label = np.arange(N)
    finite = np.isfinite(dist)
    total = np.where(finite, dist, 0.0)  # sum of member cross distances between clusters (by root)
    failed = (~finite).astype(np.int64)  # count of member pairs without affinity
    size = np.ones(N, dtype=np.int64)
    mask = np.left_shift(np.int64(1), views.astype(np.int64))
    i_idx, j_idx = np.nonzero(np.triu(dist < threshold, k=1))
    for k in np.argsort(dist[i_idx, j_idx], kind="stable"):
        a, b = label[i_idx[k]], label[j_idx[k]]
        if a == b or mask[a] & mask[b] or failed[a, b]:
            continue
        if total[a, b] / (size[a] * size[b]) >= threshold:
            continue
        label[label == b] = a
        total[a] += total[b]
        total[:, a] += total[:, b]
        failed[a] += failed[b]
        failed[:, a] += failed[:, b]
        size[a] += size[b]
        mask[a] |= mask[b]
    return label


def _fit(pts: np.ndarray, wts: np.ndarray, rig: CameraRig) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate groups (G, V, J, 2); per view median reprojection error (G, V), NaN where unused."""
    joints = triangulate(np.where(wts[..., None] > 0, pts, np.nan), rig, wts)
    err = np.linalg.norm(np.moveaxis(rig.project(joints), 0, 1) - pts, axis=-1)  # all cameras in one call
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
              max_per_view: int = MAX_PER_VIEW, min_support: float = 0.5) -> list[Person]:
    """Group one frame's per-view detections into persons (see the module docstring).

    detections[v] : (P_v, J, 2) observed pixels of view v (any order; P_v may be 0); confidences[v] :
    (P_v, J). threshold_px : pair affinity gate and per-view reprojection bound. min_support : fewest
    of the views a person should appear in (step 3) that must have detected them. Returns persons, most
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
    good &= _support(joints, used, rig) >= min_support
    good &= ~_borrowed(joints, index, used, dets, rig, threshold_px)
    pts, wts, index, joints, per_view = pts[good], wts[good], index[good], joints[good], per_view[good]
    if len(index):
        joints, per_view, index = _second_chance(pts, wts, index, joints, per_view, dets, confs, usable, rig,
                                                 threshold_px)
    nviews = (index >= 0).sum(axis=1)
    mean_err = np.where(index >= 0, per_view, 0.0).sum(axis=1) / np.maximum(nviews, 1)
    order = np.lexsort((mean_err, -nviews))
    return [Person(tuple(int(kept[v][i]) if i >= 0 else -1 for v, i in enumerate(index[g])), joints[g],
                   float(mean_err[g])) for g in order]


def _borrowed(joints, index, used, dets, rig, threshold_px) -> np.ndarray:
    """(G,) groups holding a detection that a group of more views lacking that view explains better.

    Such a small group is usually a chance two-view match of a spurious detection with one of a real
    person's; dissolved, its real detection goes back to its person in the second chance.
    """
    views = used.sum(axis=1)
    proj = rig.project(joints)  # (V, G, J, 2)
    out = np.zeros(len(index), dtype=bool)
    for g in np.flatnonzero(views < views.max()):
        for v in np.flatnonzero(used[g]):
            hosts = np.flatnonzero((views > views[g]) & ~used[:, v])
            if len(hosts):
                err = _quiet_nanmedian(np.linalg.norm(proj[v, hosts] - dets[v][index[g, v]], axis=-1))
                out[g] |= bool(np.nanmin(np.where(np.isnan(err), np.inf, err)) < threshold_px)
    return out


def _support(joints: np.ndarray, used: np.ndarray, rig: CameraRig) -> np.ndarray:
    """(G,) share of the views a person's 3D joints fall in (half their joints in the image) that saw them."""
    uv = rig.project(joints)  # (V, G, J, 2)
    inside = np.stack([cam.in_image(uv[v]) for v, cam in enumerate(rig)], axis=1)  # (G, V, J)
    finite = np.isfinite(joints).all(axis=-1).sum(axis=-1)  # (G,)
    expected = (inside.sum(axis=-1) >= 0.5 * finite[:, None]) | used
    return used.sum(axis=1) / np.maximum(expected.sum(axis=1), 1)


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
    """Median over the last axis ignoring NaN (NaN where a row has none): one sort, no warnings."""
    if values.shape[-1] == 0:
        return np.full(values.shape[:-1], np.nan)
    ordered = np.sort(values, axis=-1)  # NaN sort last
    count = np.isfinite(ordered).sum(axis=-1, keepdims=True)
    lo = np.take_along_axis(ordered, np.maximum((count - 1) // 2, 0), axis=-1)[..., 0]
    hi = np.take_along_axis(ordered, count // 2, axis=-1)[..., 0]
    return np.where(count[..., 0] > 0, 0.5 * (lo + hi), np.nan)
