"""Per-joint uncertainty of the RPSM estimate from the curvature of its objective at the optimum.

Near the optimum the unary of joint j is about -sum_v w_v |pi_v(x) - c_v|^2 / (2 s_v^2) over the views
that agree (``PeakUnary``: s_v is the noise-aware peak width), and each soft limb adds
-(|x_c - x_p| - L)^2 / (2 sigma_L^2). Their Hessian (Gauss-Newton: J_v^T J_v w_v / s_v^2 per view, u u^T /
sigma_L^2 per limb along its direction u) is the inverse covariance of the joint, treated one joint at
a time (neighbours held fixed). A joint seen by one view is still pinned by its ray and its limbs.
``joint_std`` returns sqrt(trace(cov) / 3): the per-axis standard deviation, metres.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from mvpose_ros.core.heatmaps.views import HeatmapViews
from mvpose_ros.core.skeleton import Skeleton

__all__ = ["joint_std"]

_STEP_M = 1e-3
_RIDGE = 1.0  # 1 / m^2: an unconstrained direction reads as about 1 m
_STEPS = np.vstack([_STEP_M * np.eye(3), -_STEP_M * np.eye(3)])  # (6, 3) central differences


@lru_cache(maxsize=16)
def _limb_ends(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """(edges (E, 2), ends (J, E) 1 where the joint is one end of the limb): each limb adds to both ends."""
    edges = np.array(skeleton.edges, dtype=np.int64).reshape(-1, 2)
    ends = np.zeros((skeleton.num_joints, len(edges)))
    ends[edges[:, 0], np.arange(len(edges))] = 1.0
    ends[edges[:, 1], np.arange(len(edges))] = 1.0
    return edges, ends


def joint_std(views: HeatmapViews, frames: np.ndarray, joints: np.ndarray, weight: np.ndarray, skeleton: Skeleton,
              limb_std: np.ndarray | None) -> np.ndarray:
    """(B, J) per-axis std of (B, J, 3) ``joints``; weight (B, V, J): w_v / s_v^2 of agreeing views, else 0;
    limb_std (E,) or per frame (B, E), metres, or None (no limb terms).
    """
    B, J = joints.shape[:2]
    uv = views.project((joints[:, :, None, :] + _STEPS).reshape(B, J * 6, 3), frames).reshape(B, -1, J, 6, 2)
    jac = (uv[:, :, :, :3] - uv[:, :, :, 3:]) / (2 * _STEP_M)  # (B, V, J, 3 axes, 2 px)
    jac = np.where(np.isfinite(jac), jac, 0.0)
    hessian = np.einsum("bvj,bvjax,bvjcx->bjac", weight, jac, jac) + _RIDGE * np.eye(3)
    if limb_std is not None:
        edges, ends = _limb_ends(skeleton)
        bone = joints[:, edges[:, 1]] - joints[:, edges[:, 0]]  # (B, E, 3)
        unit = bone / np.maximum(np.linalg.norm(bone, axis=-1, keepdims=True), 1e-9)
        sigma = np.broadcast_to(np.asarray(limb_std, dtype=np.float64), (B, len(edges)))[:, :, None, None]
        term = unit[..., :, None] * unit[..., None, :] / sigma ** 2
        hessian += (ends @ term.reshape(B, len(edges), 9)).reshape(B, J, 3, 3)  # both ends of every limb
    cov = np.linalg.inv(hessian)
    return np.sqrt(np.trace(cov, axis1=-2, axis2=-1) / 3.0)
