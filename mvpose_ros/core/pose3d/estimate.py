"""One set's 3D pose from its views' heatmaps: triangulated peaks, the PSM, or the recursive PSM.

The node-facing wrapper of ``triangulation`` and ``pictorial``: heatmaps (V, J, h, w) on grids whose
cameras are given (image camera + world pose, resized to the grid), returns joints (J, 3) world
metres and a per-joint confidence in [0, 1] (the mean heatmap value at the estimate's projections,
i.e. the unary of the PSM; for triangulation, the mean peak height of the views used).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.geometry.triangulation import triangulate
from mvpose_ros.core.heatmaps.maps import argmax_subpixel
from mvpose_ros.core.pose3d.limb_online import LimbTracker
from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm
from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = ["POSE_METHODS", "PoseEstimate", "estimate_pose", "estimate_pose_std", "triangulate_heatmaps"]

#: Values of rpsm_node's ``method`` parameter.
POSE_METHODS = ("triangulation", "psm", "rpsm")


def triangulate_heatmaps(maps: np.ndarray, rig: CameraRig, config: RpsmConfig) -> tuple[np.ndarray, np.ndarray]:
    """(..., V, J, h, w) heatmaps -> (joints (..., J, 3) metres, confidence (..., J)): each map's sub-pixel peak,
    peak-weighted DLT through ``rig`` (the heatmap-grid cameras). Batched over leading frame axes in one call
    (an evaluator's chunk costs what one frame does); per frame it equals rpsm_node's triangulation.
    """
    finite = np.all(np.isfinite(maps), axis=(-2, -1))  # (..., V, J): a NaN map = view missing for that joint
    uv, peak = argmax_subpixel(maps, config.peak_method)  # (..., V, J, 2), (..., V, J); NaN maps get weight 0
    weight = np.where(finite, np.clip(peak, 0.0, None), 0.0)
    uv = np.where((weight > 0)[..., None], uv, np.nan)
    joints = triangulate(uv, rig, weight)
    used = np.sum(weight > 0, axis=-2)
    with np.errstate(invalid="ignore", divide="ignore"):
        confidence = np.where(used > 0, np.sum(weight, axis=-2) / np.maximum(used, 1), 0.0)
    return joints, confidence


def estimate_pose(maps: np.ndarray, cameras: Sequence[Camera] | CameraRig, method: str, config: RpsmConfig,
                  priors: object, skeleton: Skeleton = H36M17) -> tuple[np.ndarray, np.ndarray]:
    """(V, J, h, w) heatmaps -> (joints (J, 3) metres, confidence (J,) float32) by ``method``.

    ``cameras`` are the heatmap-grid cameras in view order (a CameraRig reused across sets keeps its
    stacked parameters); ``priors`` are LimbPriors or (E,) lengths
    (unused by triangulation); method 'psm' is ``config`` with no refinement pass. Joints no view
    can support are NaN with confidence 0. Raises MvposeError on a bad method or shapes.
    """
    estimate = estimate_pose_std(maps, cameras, method, config, priors, skeleton)
    return estimate.joints, estimate.confidence


@dataclass(frozen=True)
class PoseEstimate:
    """joints (J, 3) metres; confidence (J,) float32 in [0, 1]; std (J,) float32 metres, each joint's per-axis
    standard deviation (``pose3d.uncertainty``; NaN for triangulation and for NaN joints).
    """

    joints: np.ndarray
    confidence: np.ndarray
    std: np.ndarray


def estimate_pose_std(maps: np.ndarray, cameras: Sequence[Camera] | CameraRig, method: str, config: RpsmConfig,
                      priors: object, skeleton: Skeleton = H36M17, tracker: LimbTracker | None = None) -> PoseEstimate:
    """``estimate_pose`` with the per-joint std; ``tracker`` (a ``LimbTracker`` kept by the caller, e.g. a
    node, across sets of one person) follows the person's limb lengths online (psm / rpsm).
    """
    maps = np.asarray(maps, dtype=np.float32)
    if method not in POSE_METHODS:
        raise MvposeError(f"parameter 'method' must be one of {list(POSE_METHODS)}, got '{method}'")
    if maps.ndim != 4 or maps.shape[0] != len(cameras) or maps.shape[1] != skeleton.num_joints:
        raise MvposeError(f"heatmaps must be (V={len(cameras)}, J={skeleton.num_joints}, h, w), got {maps.shape}")
    rig = cameras if isinstance(cameras, CameraRig) else CameraRig(tuple(cameras))
    std = np.full(skeleton.num_joints, np.nan)
    if method == "triangulation":
        joints, confidence = triangulate_heatmaps(maps, rig, config)
    else:
        config = replace(config, passes=0) if method == "psm" else config
        result = estimate_psm(maps, rig, priors, config, skeleton, tracker=tracker)
        joints, confidence = result.joints, result.scores
        std = result.std if result.std is not None else std
    finite = np.all(np.isfinite(joints), axis=-1)
    confidence = np.where(finite, confidence, 0.0)
    return PoseEstimate(joints, np.clip(confidence, 0.0, 1.0).astype(np.float32),
                        np.where(finite, std, np.nan).astype(np.float32))
