"""Pose accuracy metrics: MPJPE (protocol 1), PA-MPJPE, per joint / frame / action, and the 2D JDR.

All metrics are NaN-aware: a joint missing (NaN) in the prediction or the ground truth is left out of
3D errors, and ``missing_joints`` counts what was left out. Units pass through: metres in, metres out.
Shapes: poses ``(..., J, 3)`` (usually ``(F, J, 3)``), 2D joints ``(..., J, 2)`` pixels.

JDR (joint detection rate, the paper's 2D metric): a joint counts as detected when its 2D error is at
most ``threshold * head_size`` (threshold 0.5, ``<=`` as in the official evaluation). A missing prediction
counts as not detected; a joint whose ground truth is missing or not visible is left out of the rate.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = [
    "joint_errors",
    "per_frame_errors",
    "missing_joints",
    "mpjpe",
    "mpjpe_per_joint",
    "procrustes_align",
    "pa_mpjpe",
    "mpjpe_per_action",
    "jdr",
    "head_size_from_joints",
    "head_size_from_crop",
    "jdr_report",
    "HEAD_SEGMENTS",
]

#: Head size definitions per skeleton: segments (joint a, joint b, factor), head size = factor * |b - a| in
#: 2D, the first segment whose joints are present winning. H36M: its neck_nose joint sits at nose height,
#: 115 mm below the head-top end site, so twice that segment (23 cm) stands for the chin-to-crown head
#: height, i.e. MPII's head segment upper_neck -> head_top. It is close to the official stand-in (crop
#: side / 10) when a full-body crop spans about 2.3 m (a 1.8 m person plus margin): an estimate, not a
#: measured equivalence. The union joint set uses its H36M joints, else MPII's.
HEAD_SEGMENTS: dict[str, tuple[tuple[str, str, float], ...]] = {
    "h36m17": (("neck_nose", "head", 2.0),),
    "h36m_mpii_union20": (("neck_nose", "head", 2.0), ("mpii_upper_neck", "mpii_head_top", 1.0)),
    "mpii16": (("upper_neck", "head_top", 1.0),),
}
_OFFICIAL_CROP_DIVISOR = 10.0
_RESERVED_ACTIONS = ("Average", "AllFrames")
#: Table-3 style groups: paired joints (mean of left and right) first, then single joints by official name.
_PAIRED_GROUPS = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")
_SINGLE_LABELS = {"pelvis": "Root", "spine": "Belly", "thorax": "Neck", "neck_nose": "Nose", "head": "Head"}


def _pair(pred: np.ndarray, gt: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape or pred.ndim < 2:
        raise MvposeError(f"{what}: prediction {pred.shape} and ground truth {gt.shape} must both be (..., J, D)")
    return pred, gt


def joint_errors(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Euclidean error of every joint: (..., J, D) x2 -> (..., J); NaN where either side is missing."""
    pred, gt = _pair(pred, gt, "joint errors")
    return np.linalg.norm(pred - gt, axis=-1)


def missing_joints(pred: np.ndarray, gt: np.ndarray) -> int:
    """How many (frame, joint) entries the 3D metrics leave out (NaN on either side)."""
    return int(np.isnan(joint_errors(pred, gt)).sum())


def _masked_mean(errors: np.ndarray, axis: int | tuple[int, ...] | None) -> np.ndarray:
    valid = np.isfinite(errors)
    counts = valid.sum(axis=axis)
    total = np.where(valid, errors, 0.0).sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, total / np.maximum(counts, 1), np.nan)


def per_frame_errors(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Mean joint error of each pose: (..., J, D) x2 -> (...,); NaN for a pose with no valid joint."""
    return _masked_mean(joint_errors(pred, gt), axis=-1)


def mpjpe(pred: np.ndarray, gt: np.ndarray) -> float:
    """Mean per-joint position error, protocol 1 (world coordinates, no alignment), over all valid joints.

    Pools every valid (frame, joint) entry, so a frame with missing joints weighs less. NaN if none is valid.
    """
    return float(_masked_mean(joint_errors(pred, gt), axis=None))


def mpjpe_per_joint(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Mean error of each joint over all poses: (..., J, D) x2 -> (J,); NaN for a joint never valid."""
    errors = joint_errors(pred, gt)
    return _masked_mean(errors.reshape(-1, errors.shape[-1]), axis=0)


def procrustes_align(pred: np.ndarray, gt: np.ndarray, scale: bool = True) -> np.ndarray:
    """Best similarity transform (scale, rotation, translation) of each pred pose onto its gt pose.

    pred, gt: (..., J, 3); fitted per pose on the joints valid in both (least squares, no reflection),
    applied to all of pred's joints. Returns (..., J, 3); a pose with fewer than 3 valid joints is NaN.
    ``scale=False`` fits a rigid transform.
    """
    pred, gt = _pair(pred, gt, "procrustes")
    if pred.shape[-1] != 3:
        raise MvposeError(f"procrustes: poses must be (..., J, 3), got {pred.shape}")
    valid = np.isfinite(pred).all(axis=-1) & np.isfinite(gt).all(axis=-1)  # (..., J)
    weight = valid[..., None].astype(np.float64)
    count = weight.sum(axis=-2)  # (..., 1)
    safe = np.maximum(count, 1.0)
    p = np.where(valid[..., None], pred, 0.0)
    g = np.where(valid[..., None], gt, 0.0)
    mu_p = p.sum(axis=-2) / safe  # (..., 3)
    mu_g = g.sum(axis=-2) / safe
    p0 = (p - mu_p[..., None, :]) * weight
    g0 = (g - mu_g[..., None, :]) * weight
    u, s, vt = np.linalg.svd(np.swapaxes(p0, -1, -2) @ g0)  # H = P^T G = U S V^T
    v = np.swapaxes(vt, -1, -2)
    d = np.sign(np.linalg.det(v @ np.swapaxes(u, -1, -2)))
    d = np.where(d == 0, 1.0, d)
    fix = np.ones(s.shape)
    fix[..., -1] = d
    rotation = (v * fix[..., None, :]) @ np.swapaxes(u, -1, -2)  # R = V diag(1, 1, d) U^T
    if scale:
        spread = (p0**2).sum(axis=(-1, -2))
        with np.errstate(invalid="ignore", divide="ignore"):
            factor = np.where(spread > 0, (s * fix).sum(axis=-1) / spread, np.nan)
    else:
        factor = np.ones(s.shape[:-1])
    translation = mu_g - factor[..., None] * np.einsum("...ij,...j->...i", rotation, mu_p)
    aligned = factor[..., None, None] * pred @ np.swapaxes(rotation, -1, -2) + translation[..., None, :]
    return np.where((count[..., 0] >= 3)[..., None, None], aligned, np.nan)


def pa_mpjpe(pred: np.ndarray, gt: np.ndarray, scale: bool = True) -> float:
    """MPJPE after per-pose Procrustes alignment of pred onto gt (protocol 2). NaN-aware like ``mpjpe``."""
    return mpjpe(procrustes_align(pred, gt, scale=scale), gt)


def mpjpe_per_action(
    pred: np.ndarray, gt: np.ndarray, actions: Sequence[str], aligned: bool = False
) -> dict[str, float]:
    """MPJPE of each action, in order of first appearance, plus two averages.

    pred, gt: (F, J, 3); actions: F labels. 'Average' is the mean over actions of the action means (how
    the paper and H36M tables average); 'AllFrames' pools every valid joint of every frame. An action whose
    frames hold no valid joint is NaN and left out of 'Average'. ``aligned`` gives PA-MPJPE instead.
    """
    pred, gt = _pair(pred, gt, "mpjpe per action")
    if pred.ndim != 3:
        raise MvposeError(f"mpjpe per action: poses must be (F, J, 3), got {pred.shape}")
    labels = np.asarray([str(a) for a in actions])
    if labels.shape != (pred.shape[0],):
        raise MvposeError(f"mpjpe per action: {labels.size} action labels for {pred.shape[0]} frames")
    clash = [name for name in _RESERVED_ACTIONS if name in labels]
    if clash:
        raise MvposeError(f"mpjpe per action: action names {clash} are reserved for the averages")
    if aligned:
        pred = procrustes_align(pred, gt)
    errors = joint_errors(pred, gt)
    valid = np.isfinite(errors)
    names, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    sums = np.bincount(inverse, weights=np.where(valid, errors, 0.0).sum(axis=1), minlength=names.size)
    counts = np.bincount(inverse, weights=valid.sum(axis=1), minlength=names.size)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    order = np.argsort(first)
    result = {str(names[k]): float(means[k]) for k in order}
    result["Average"] = _finite_mean(means)
    result["AllFrames"] = float(sums.sum() / counts.sum()) if counts.sum() > 0 else float("nan")
    return result


def jdr(
    pred_2d: np.ndarray,
    gt_2d: np.ndarray,
    head_size: np.ndarray | float,
    visible: np.ndarray | None = None,
    threshold: float = 0.5,
) -> np.ndarray:
    """Joint detection rate of each joint: fraction of valid joints with 2D error <= threshold * head size.

    pred_2d, gt_2d: (..., J, 2) pixels; head_size: (...,) pixels or a scalar (one per image); visible:
    optional (..., J) bool. Left out: gt missing, not visible, or head size not finite and positive.
    Returns (J,) rates in [0, 1], NaN for a joint with no valid entry.
    """
    pred, gt = _pair(pred_2d, gt_2d, "jdr")
    lead = gt.shape[:-2]
    try:
        head = np.broadcast_to(np.asarray(head_size, dtype=np.float64), lead)
        vis = np.broadcast_to(np.asarray(True if visible is None else visible, dtype=bool), gt.shape[:-1])
    except ValueError as exc:
        raise MvposeError(f"jdr: head_size / visible do not match joints {gt.shape}") from exc
    head_ok = np.isfinite(head) & (head > 0)
    valid = np.isfinite(gt).all(axis=-1) & vis & head_ok[..., None]
    error = np.linalg.norm(pred - gt, axis=-1)
    with np.errstate(invalid="ignore"):
        hit = valid & (error <= threshold * head[..., None])  # NaN error (missing prediction) -> miss
    num_joints = gt.shape[-2]
    counts = valid.reshape(-1, num_joints).sum(axis=0)
    hits = hit.reshape(-1, num_joints).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, hits / np.maximum(counts, 1), np.nan)


def head_size_from_joints(gt_2d: np.ndarray, skeleton: Skeleton = H36M17, factor: float | None = None) -> np.ndarray:
    """Head size per image from ground-truth 2D joints, by the segments of HEAD_SEGMENTS.

    gt_2d: (..., J, 2) pixels -> (...,) pixels, NaN where no segment has both joints. H36M17: 2 x the 2D
    distance neck_nose -> head; MPII16: the distance upper_neck -> head_top. ``factor`` replaces the
    segment's factor. A foreshortened head (seen from above) gives a smaller size.
    Raises MvposeError for a skeleton with no head segment here.
    """
    if skeleton.name not in HEAD_SEGMENTS:
        raise MvposeError(f"head size: no head segment defined for skeleton '{skeleton.name}'")
    gt = np.asarray(gt_2d, dtype=np.float64)
    if gt.ndim < 2 or gt.shape[-2] != skeleton.num_joints:
        raise MvposeError(f"head size: joints must be (..., {skeleton.num_joints}, D), got {gt.shape}")
    size = np.full(gt.shape[:-2], np.nan)
    for a, b, default in HEAD_SEGMENTS[skeleton.name]:
        scale = default if factor is None else float(factor)
        segment = scale * np.linalg.norm(gt[..., skeleton.index(b), :] - gt[..., skeleton.index(a), :], axis=-1)
        size = np.where(np.isnan(size), segment, size)
    return size


def head_size_from_crop(crop_size: np.ndarray | float) -> np.ndarray:
    """The official code's head-size stand-in: side of the square network input / 10 (256 px -> 25.6 px).

    Only meaningful when the 2D joints are in that crop's pixel coordinates. Scalar or array in, same shape out.
    """
    return np.asarray(crop_size, dtype=np.float64) / _OFFICIAL_CROP_DIVISOR


def _finite_mean(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else float("nan")


def jdr_report(rates: np.ndarray, skeleton: Skeleton = H36M17) -> dict[str, float]:
    """Group per-joint rates (J,) like the paper's Table 3: Shoulder ... Ankle (mean of l_/r_), then singles.

    Singles use the official code's names for H36M joints (Root, Belly, Neck, Nose, Head), else the joint
    name. 'Average' is the mean over all joints with a finite rate (as in the official evaluation).
    """
    rates = np.asarray(rates, dtype=np.float64)
    if rates.shape != (skeleton.num_joints,):
        raise MvposeError(f"jdr report: rates must be ({skeleton.num_joints},), got {rates.shape}")
    names = skeleton.joint_names
    report: dict[str, float] = {}
    paired: set[int] = set()
    for group in _PAIRED_GROUPS:
        members = [names.index(f"{side}_{group}") for side in ("l", "r") if f"{side}_{group}" in names]
        if members:
            paired.update(members)
            report[group.capitalize()] = _finite_mean(rates[members])
    for j, name in enumerate(names):
        if j not in paired:
            report[_SINGLE_LABELS.get(name, name)] = float(rates[j])
    report["Average"] = _finite_mean(rates)
    return report
