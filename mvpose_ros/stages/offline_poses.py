"""3D poses from a bag's BlazePose detections, offline: the choice among association, triangulation, robust
triangulation and the RPSM over detection heatmaps (``mvpose detect``).

``estimate_poses`` is pure (arrays in, arrays out); ``detect_poses`` runs the detector over a bag (io), estimates
and writes the pose bag. It sits here, above detectors and the 3D methods, as the 2D-stage choice does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["METHODS", "MIN_CONFIDENCE", "estimate_poses", "detect_poses"]

METHODS = ("association", "triangulation", "robust", "rpsm")
#: Detections below this confidence count as missing.
MIN_CONFIDENCE = 0.5
_ASSOC_PX = 30.0


def estimate_poses(points: np.ndarray, confidence: np.ndarray, rig, method: str = "association") -> np.ndarray:
    """(F, 17, 3) world metres from (F, V, 17, 2) detections and (F, V, 17) confidences by ``method``."""
    from mvpose_ros.core.evaluation.quality import confident_points
    from mvpose_ros.core.geometry.triangulation import triangulate, triangulate_robust
    from mvpose_ros.core.people.association import associate

    if method not in METHODS:
        raise MvposeError(f"--method must be one of {list(METHODS)}, got '{method}'")
    usable = confident_points(points, confidence, MIN_CONFIDENCE)
    weights = np.where(np.isfinite(usable[..., 0]), np.nan_to_num(confidence), 0.0)
    if method == "triangulation":
        return triangulate(usable, rig, weights)
    if method == "robust":
        return triangulate_robust(usable, rig, weights)[0]
    keep = np.zeros(points.shape[:2], dtype=bool)  # (F, V): views association keeps
    for f in range(points.shape[0]):  # per frame: 2^V combinations each, tiny
        persons = associate([p[None] for p in usable[f]], [w[None] for w in weights[f]], rig, threshold_px=_ASSOC_PX)
        if persons:
            keep[f, [v for v, i in enumerate(persons[0].views) if i >= 0]] = True
    if method == "association":
        return triangulate(np.where(keep[:, :, None, None], usable, np.nan), rig, weights * keep[:, :, None])
    from mvpose_ros.core.detectors.blazepose import keypoints_to_heatmaps
    from mvpose_ros.core.heatmaps.grid import heatmap_camera
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors
    from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm

    grid = (max(2, round(rig[0].width / 10)), max(2, round(rig[0].height / 10)))
    cams = [heatmap_camera(c, *grid) for c in rig]
    maps = np.stack([keypoints_to_heatmaps(points[:, v], weights[:, v], (c.width, c.height), grid, 2.0)
                     for v, c in enumerate(rig)], axis=1)
    maps = np.where(keep[:, :, None, None, None], maps, np.nan)
    return estimate_psm(maps, cams, LimbPriors.default(), RpsmConfig()).joints


def detect_poses(bag: Path, cache: Path, poses_bag: Path | None = None, method: str = "association",
                 max_shift: int | None = None) -> dict:
    """Detect on every image of ``bag`` (cached in ``cache``); with ``poses_bag``, estimate and write the poses;
    with ``max_shift``, estimate per-camera frame offsets. Returns the summary ``mvpose detect`` prints.
    """
    from mvpose_ros.io.detections import detect_bag
    from mvpose_ros.io.pose_bag import write_pose_bag

    if poses_bag is not None and poses_bag.exists():
        raise MvposeError(f"--poses: '{poses_bag}' exists already; choose a new output path")
    rig, stamps, points, conf = detect_bag(bag, cache)
    summary = {"frames": int(len(stamps)), "views": len(rig), "detections": str(cache),
               "detection_rate": float(np.mean(conf >= MIN_CONFIDENCE)) if conf.size else 0.0}
    if poses_bag is not None:
        poses = estimate_poses(points, conf, rig, method)
        write_pose_bag(poses_bag, rig, stamps, poses)
        summary.update(poses=str(poses_bag), method=method,
                       pose_rate=float(np.mean(np.isfinite(poses).all(-1).any(-1))) if len(poses) else 0.0)
    if max_shift is not None:
        from mvpose_ros.core.timing.time_offsets import estimate_frame_offsets

        usable = np.where(conf >= MIN_CONFIDENCE, conf, 0.0)
        estimate = estimate_frame_offsets(points, usable, rig, max_shift=max_shift)
        summary.update(offsets=",".join(str(o) for o in estimate.offsets),
                       offsets_reprojection_px=round(estimate.reprojection_px, 2),
                       unshifted_reprojection_px=round(estimate.reprojection_px_unshifted, 2))
    return summary
