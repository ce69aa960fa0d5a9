"""Label-free quality of 3D poses against 2D evidence (for real video, where no 3D ground truth exists).

Four figures, each computable from arrays alone (poses (F, J, 3) metres, detections (F, V, J, 2) observed
pixels with confidences (F, V, J), a CameraRig):

reprojection error
    pixels between each 3D joint projected into a view and that view's detection (confident ones only).
    Low values mean the views agree with the estimate; it cannot catch an error every view shares.
bone-length stability
    per bone, the standard deviation of its length over the frames (mm). A rigid body keeps its bone
    lengths, so spread measures depth jitter and mixed-up joints.
leave-one-view-out (LOO)
    for each view, the joints triangulated from the other views alone, projected into the held-out view,
    against its detection (px). It needs no pose estimate: it scores the rig and the detector together
    (calibration, synchronisation, detector consistency), and a view with a high LOO error is suspect.
pose rate
    share of frames whose estimate has at least one finite joint.

A detection counts when its confidence is at least ``min_confidence``; missing data is NaN and medians
ignore it (NaN when nothing is left).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import cv2
import numpy as np

from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.geometry.triangulation import triangulate, triangulate_robust
from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = [
    "LIMB_JOINTS",
    "confident_points",
    "reprojection_px",
    "bone_length_std",
    "bone_length_mad",
    "leave_one_view_out_px",
    "pose_rate",
    "nan_median",
    "assess",
    "json_ready",
    "draw_overlay",
]

#: H36M17 indices of the 12 limb joints (hips, knees, ankles, shoulders, elbows, wrists): the joints every
#: detector defines alike (pelvis, spine and thorax are means of them; neck and head depend on the detector).
LIMB_JOINTS = tuple(H36M17.index(f"{s}_{j}") for s in ("l", "r")
                    for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist"))


#: Bone colours (RGB) by the child joint's side prefix; others green.
_SIDE_COLOURS = {"l_": (60, 140, 255), "r_": (255, 140, 0)}


def _check(poses: np.ndarray | None, points: np.ndarray, confidence: np.ndarray, rig: CameraRig) -> None:
    if points.ndim != 4 or points.shape[-1] != 2 or points.shape[1] != len(rig):
        raise MvposeError(f"detections must be (F, V={len(rig)}, J, 2), got {points.shape}")
    if confidence.shape != points.shape[:-1]:
        raise MvposeError(f"detection confidences must be (F, V, J) = {points.shape[:-1]}, got {confidence.shape}")
    if poses is not None and (poses.ndim != 3 or poses.shape != (points.shape[0], points.shape[2], 3)):
        raise MvposeError(f"poses must be (F={points.shape[0]}, J={points.shape[2]}, 3), got {poses.shape}")


def confident_points(points: np.ndarray, confidence: np.ndarray, min_confidence: float) -> np.ndarray:
    """(..., 2) points with those whose (...) confidence is below ``min_confidence`` (or NaN) set to NaN."""
    keep = np.nan_to_num(np.asarray(confidence, dtype=np.float64), nan=-1.0) >= min_confidence
    return np.where(keep[..., None], np.asarray(points, dtype=np.float64), np.nan)


def reprojection_px(poses: np.ndarray, points: np.ndarray, confidence: np.ndarray, rig: CameraRig,
                    min_confidence: float = 0.5) -> np.ndarray:
    """(F, V, J) px between each 3D joint's projection and the confident detection; NaN if either is missing.

    poses (F, J, 3) world metres; points (F, V, J, 2) observed pixels; confidence (F, V, J).
    """
    poses, points = np.asarray(poses, dtype=np.float64), np.asarray(points, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    _check(poses, points, confidence, rig)
    observed = confident_points(points, confidence, min_confidence)
    projected = np.moveaxis(rig.project(poses), 0, 1)  # (V, F, J, 2) -> (F, V, J, 2)
    return np.linalg.norm(projected - observed, axis=-1)


def bone_length_std(poses: np.ndarray, skeleton: Skeleton = H36M17) -> np.ndarray:
    """(E,) standard deviation over frames of each bone's length (metres), frames missing a bone skipped.

    NaN for a bone seen in fewer than 2 frames.
    """
    lengths = skeleton.bone_lengths(np.asarray(poses, dtype=np.float64))  # (F, E)
    seen = np.isfinite(lengths).sum(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN bones: handled below
        std = np.nanstd(lengths, axis=0)
    return np.where(seen >= 2, std, np.nan)


def bone_length_mad(poses: np.ndarray, skeleton: Skeleton = H36M17) -> np.ndarray:
    """(E,) robust spread of each bone's length over frames: 1.4826 x median absolute deviation (metres).

    Equals the std for Gaussian jitter but ignores a minority of wild frames, so std >> MAD says "a few
    frames are badly wrong" while std ~ MAD says "every frame jitters". NaN for a bone seen < 2 times.
    """
    lengths = skeleton.bone_lengths(np.asarray(poses, dtype=np.float64))  # (F, E)
    seen = np.isfinite(lengths).sum(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mad = 1.4826 * np.nanmedian(np.abs(lengths - np.nanmedian(lengths, axis=0)), axis=0)
    return np.where(seen >= 2, mad, np.nan)


def leave_one_view_out_px(points: np.ndarray, confidence: np.ndarray, rig: CameraRig, min_confidence: float = 0.5,
                          robust: bool = False) -> np.ndarray:
    """(F, V, J) px: joints triangulated without view v, projected into v, against v's confident detection.

    Needs >= 3 views (2 others); NaN where the others cannot triangulate or v has no detection.
    ``robust``: triangulate the others with ``triangulate_robust`` (rejects a disagreeing view).
    """
    points, confidence = np.asarray(points, dtype=np.float64), np.asarray(confidence, dtype=np.float64)
    _check(None, points, confidence, rig)
    if len(rig) < 3:
        raise MvposeError(f"leave-one-view-out needs at least 3 views, the rig has {len(rig)}")
    observed = confident_points(points, confidence, min_confidence)
    weights = np.where(np.isfinite(observed[..., 0]), np.nan_to_num(confidence), 0.0)
    errors = np.full(points.shape[:-1], np.nan)
    for v in range(len(rig)):  # V is small; each call is vectorized over frames and joints
        others = [u for u in range(len(rig)) if u != v]
        sub = rig.subset(others)
        if robust:
            joints, _ = triangulate_robust(observed[:, others], sub, weights[:, others])
        else:
            joints = triangulate(observed[:, others], sub, weights[:, others])
        errors[:, v] = np.linalg.norm(rig[v].project(joints) - observed[:, v], axis=-1)
    return errors


def pose_rate(poses: np.ndarray) -> float:
    """Share of frames of (F, J, 3) ``poses`` with at least one finite joint (NaN for F = 0)."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape[0] == 0:
        return float("nan")
    return float(np.mean(np.isfinite(poses).all(axis=-1).any(axis=-1)))


def nan_median(values: np.ndarray) -> float:
    """Median of the finite entries; NaN when there are none."""
    values = np.asarray(values, dtype=np.float64)
    finite = values[np.isfinite(values)]
    return float(np.median(finite)) if finite.size else float("nan")


def assess(poses: np.ndarray, points: np.ndarray, confidence: np.ndarray, rig: CameraRig,
           joints: Sequence[int] | None = LIMB_JOINTS, min_confidence: float = 0.5,
           skeleton: Skeleton = H36M17, window: tuple[int, int] = (30, 70)) -> dict:
    """All four figures as a JSON-ready dict (px, mm, shares).

    poses (F, J, 3) metres, points (F, V, J, 2) px, confidence (F, V, J); ``joints``: the joint indices the
    pixel medians use (None: all); bones count when both ends are in ``joints`` (all bones when None).
    ``window`` (first, last) frames get their own reprojection median (``reprojection_px_median_30_70``
    for the default; the Pose2Sim clip's hard frames). Keys: frames, views, reprojection_px_median,
    reprojection_px_p90, reprojection_px_median_per_view, reprojection_px_median_<a>_<b>,
    bone_length_std_mm_median, bone_length_std_mm (per bone name), bone_length_mad_mm_median, loo_px_median,
    loo_px_median_per_view, pose_rate, detection_rate (confident detections / (F V J) on ``joints``).
    """
    poses = np.asarray(poses, dtype=np.float64)
    points, confidence = np.asarray(points, dtype=np.float64), np.asarray(confidence, dtype=np.float64)
    _check(poses, points, confidence, rig)
    sel = np.arange(points.shape[2]) if joints is None else np.asarray(joints, dtype=int)
    reproj = reprojection_px(poses, points, confidence, rig, min_confidence)[..., sel]
    loo = leave_one_view_out_px(points, confidence, rig, min_confidence)[..., sel] if len(rig) >= 3 else None
    std = bone_length_std(poses, skeleton) * 1e3
    chosen = set(sel.tolist())
    bones = [e for e, (p, c) in enumerate(skeleton.edges) if joints is None or (p in chosen and c in chosen)]
    a, b = window
    finite = reproj[np.isfinite(reproj)]
    return {
        "frames": int(points.shape[0]),
        "views": len(rig),
        "reprojection_px_median": nan_median(reproj),
        "reprojection_px_p90": float(np.percentile(finite, 90)) if finite.size else float("nan"),
        "reprojection_px_median_per_view": {rig[v].name: nan_median(reproj[:, v]) for v in range(len(rig))},
        f"reprojection_px_median_{a}_{b}": nan_median(reproj[a:b + 1]),
        "bone_length_std_mm_median": nan_median(std[bones]),
        "bone_length_std_mm": {skeleton.edge_names[e]: float(std[e]) for e in bones},
        "bone_length_mad_mm_median": nan_median((bone_length_mad(poses, skeleton) * 1e3)[bones]),
        "loo_px_median": nan_median(loo) if loo is not None else float("nan"),
        "loo_px_median_per_view": ({rig[v].name: nan_median(loo[:, v]) for v in range(len(rig))}
                                   if loo is not None else {}),
        "pose_rate": pose_rate(poses),
        "detection_rate": float(np.mean(np.nan_to_num(confidence[..., sel], nan=-1.0) >= min_confidence)),
    }


def json_ready(value: object) -> object:
    """``value`` with every non-finite float replaced by None (strict JSON has no NaN)."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, float | np.floating):
        return float(value) if np.isfinite(value) else None
    return value


def draw_overlay(image: np.ndarray, projected: np.ndarray, detected: np.ndarray | None = None,
                 skeleton: Skeleton = H36M17, thickness: int | None = None) -> np.ndarray:
    """A copy of ``image`` (H, W, 3) uint8 RGB with the reprojected skeleton (J, 2) px drawn on it.

    Reprojected bones: green, left side blue-ish, right side orange; detections (J, 2) (optional):
    white dots joined to their reprojection by a red line (the residual). NaN joints are skipped.
    """
    out = np.ascontiguousarray(np.array(image, dtype=np.uint8, copy=True))
    h, w = out.shape[:2]
    t = thickness or max(2, round(max(h, w) / 400))
    proj = np.asarray(projected, dtype=np.float64)

    def ok(p: np.ndarray) -> bool:
        return bool(np.all(np.isfinite(p)) and np.all(np.abs(p) < 1e5))

    def pt(p: np.ndarray) -> tuple[int, int]:
        return int(round(p[0])), int(round(p[1]))

    for parent, child in skeleton.edges:
        if ok(proj[parent]) and ok(proj[child]):
            name = skeleton.joint_names[child]
            colour = _SIDE_COLOURS.get(name[:2], (0, 220, 0))
            cv2.line(out, pt(proj[parent]), pt(proj[child]), colour, t, cv2.LINE_AA)
    if detected is not None:
        det = np.asarray(detected, dtype=np.float64)
        for j in range(min(len(det), len(proj))):
            if ok(det[j]):
                if ok(proj[j]):
                    cv2.line(out, pt(det[j]), pt(proj[j]), (255, 0, 0), max(1, t // 2), cv2.LINE_AA)
                cv2.circle(out, pt(det[j]), t + 1, (255, 255, 255), -1, cv2.LINE_AA)
    return out
