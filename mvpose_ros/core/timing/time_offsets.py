"""Frame offsets between unsynchronized videos, estimated from their 2D detections.

Videos of a real rig rarely start on the same frame. If camera ``v`` started
``o_v`` frames early, frame ``k`` of the scene is its frame ``k + o_v``. The
offsets that make the views agree are the ones that minimize the multi-view
reprojection error of the triangulated detections, so we search them directly:
coordinate descent over one camera's shift at a time (the others held), each
candidate scored by the median reprojection error over every overlapping frame
and joint at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.geometry.triangulation import reprojection_errors, triangulate
from mvpose_ros.errors import MvposeError

__all__ = ["OffsetEstimate", "estimate_frame_offsets", "shifted_views"]


@dataclass(frozen=True)
class OffsetEstimate:
    """Non-negative frame offsets per camera (the convert tools' ``--offsets``) and their score."""

    offsets: tuple[int, ...]
    reprojection_px: float
    reprojection_px_unshifted: float


def shifted_views(points: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """(F, V, J, K) per-camera series -> (F', V, J, K) with camera v read at frame k + shifts[v] - min(shifts).

    F' = F - (max(shifts) - min(shifts)): only frames every camera has.
    """
    shifts = np.asarray(shifts, dtype=int)
    base = shifts - shifts.min()
    span = points.shape[0] - base.max()
    if span <= 0:
        raise MvposeError(f"frame shifts {shifts.tolist()} leave no frame common to all cameras")
    return np.stack([points[b:b + span, v] for v, b in enumerate(base)], axis=1)


def _score(points: np.ndarray, conf: np.ndarray, rig: CameraRig, shifts: np.ndarray) -> float:
    uv = shifted_views(points, shifts)
    c = shifted_views(conf[..., None], shifts)[..., 0]
    joints = triangulate(uv, rig, c)
    errors = reprojection_errors(joints, uv, rig)
    errors = errors[(c > 0) & np.isfinite(errors)]
    return float(np.median(errors)) if errors.size else np.inf


def estimate_frame_offsets(
    points: np.ndarray, confidences: np.ndarray | None, rig: CameraRig, max_shift: int = 10, sweeps: int = 3
) -> OffsetEstimate:
    """Offsets that minimize the median reprojection error of detections (F, V, J, 2) px.

    confidences : (F, V, J) or None (all 1); joints with confidence 0 or NaN points are ignored.
    max_shift : largest shift tried per camera, frames (every camera is moved in turn);
    the result is made non-negative: the camera that started last gets 0, the others how many frames
    earlier they started.
    Raises MvposeError on wrong shapes or too few frames.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 4 or points.shape[-1] != 2 or points.shape[1] != len(rig):
        raise MvposeError(f"detections must be (F, {len(rig)}, J, 2), got {points.shape}")
    conf = np.ones(points.shape[:3]) if confidences is None else np.asarray(confidences, dtype=np.float64)
    if conf.shape != points.shape[:3]:
        raise MvposeError(f"confidences must be {points.shape[:3]}, got {conf.shape}")
    if points.shape[0] <= 2 * max_shift + 1:
        raise MvposeError(f"{points.shape[0]} frames are too few to search shifts of up to {max_shift} frames")
    conf = np.where(np.isfinite(conf) & np.isfinite(points).all(-1), conf, 0.0)
    shifts = np.zeros(len(rig), dtype=int)
    unshifted = best = _score(points, conf, rig, shifts)
    candidates = np.arange(-max_shift, max_shift + 1)
    for _ in range(sweeps):
        changed = False
        for v in range(len(rig)):
            scores = []
            for s in candidates:
                trial = shifts.copy()
                trial[v] = s
                scores.append(_score(points, conf, rig, trial))
            k = int(np.argmin(scores))
            if scores[k] < best - 1e-9:
                shifts[v], best, changed = candidates[k], scores[k], True
        if not changed:
            break
    return OffsetEstimate(tuple(int(s) for s in shifts - shifts.min()), best, unshifted)
