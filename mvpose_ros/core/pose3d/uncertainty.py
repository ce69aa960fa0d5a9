"""Per-joint uncertainty of the RPSM estimate: curvature, residuals and rejected views of its objective.

Near the optimum the unary of joint j is about -sum_v w_v |pi_v(x) - c_v|^2 / (2 s_v^2) over the views
that agree (``PeakUnary``: s_v is the noise-aware peak width), and each soft limb adds
-(|x_c - x_p| - L)^2 / (2 sigma_L^2). Their Hessian (Gauss-Newton: J_v^T J_v w_v / s_v^2 per view, u u^T /
sigma_L^2 per limb along its direction u) is the inverse covariance of the joint, treated one joint at
a time (neighbours held fixed). Three things make it rank joints by their error (measured in
``bench/bench_rpsm_accuracy.py``'s per-joint rows, where the 2D noise differs per joint and view):

- **A posteriori scale.** s_v is the frame's noise, shared by all joints; a joint whose agreeing views
  miss each other by more (a wrist against a hip) gets its view terms divided by its own chi^2 per degree
  of freedom, (k + sum_v w_v r_v^2 / s_v^2) / (k + 2 n - 3) over its n agreeing views, shrunk towards 1
  (the frame's noise) by k = 2 pseudo-observations: with 4 views there are only 5 degrees of freedom.
- **Rejected views.** A view the robust floor left out may be the right one (a swap or an outlier in
  the views that were kept). Each adds the shift one Gauss-Newton step towards it would make, squared,
  times the posterior odds of that hypothesis: even prior odds times exp(-(score drop of the step)).
- **Limb-only placement.** A joint pinned by one ray and its limbs has a direction only the limb length
  bounds: the curvature is raised to at least 3 / L^2 in every direction (L its longest limb at the
  estimate), a std of at most L / sqrt(3) per axis, as for a point on the sphere around its neighbour,
  instead of the flat ridge's 1 m; directions the views see keep their own curvature.

``joint_std`` returns sqrt(trace(cov) / 3): the per-axis standard deviation, metres.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from mvpose_ros.core.heatmaps.views import HeatmapViews
from mvpose_ros.core.pose3d.peak_unary import PeakUnary
from mvpose_ros.core.skeleton import Skeleton

__all__ = ["PARTS", "joint_std", "view_residuals"]

_STEP_M = 1e-3
_RIDGE = 1.0  # 1 / m^2: a joint without limbs reads as about 1 m along an unconstrained direction
_LIMB_RANGE_M = (0.05, 1.0)  # the limb length that bounds a joint's ridge, clipped to plausible limbs
_PSEUDO_DOF = 2.0  # k: pseudo-observations at the frame's noise that the a posteriori scale is shrunk with
_REJECTED_ODDS = 1.0  # prior odds that a view the floor rejected is the right one
_STEPS = np.vstack([_STEP_M * np.eye(3), -_STEP_M * np.eye(3)])  # (6, 3) central differences
_EYE3 = np.eye(3)
#: The terms beyond the plain curvature (module docstring); ``joint_std(parts=())`` is the curvature alone.
PARTS = ("a_posteriori", "rejected_views", "limb_ridge")


@lru_cache(maxsize=16)
def _limb_ends(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """(edges (E, 2), ends (J, E) 1 where the joint is one end of the limb): each limb adds to both ends."""
    edges = np.array(skeleton.edges, dtype=np.int64).reshape(-1, 2)
    ends = np.zeros((skeleton.num_joints, len(edges)))
    ends[edges[:, 0], np.arange(len(edges))] = 1.0
    ends[edges[:, 1], np.arange(len(edges))] = 1.0
    return edges, ends


def view_residuals(unary: PeakUnary, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each view's best peak is against the estimate's (B, V, J, 2) projections ``uv`` (heatmap px).

    Returns residuals (B, V, J, 2) projection minus the peak that scores best there (NaN behind a
    camera), that peak's variance s^2 (B, V, J) and the floored log-likelihood (B, V, J), as the unary
    scores it (``PeakUnary.view_log_likelihood`` at no extra blur).
    """
    du = uv[..., 0][..., None] - unary.pu  # (B, V, J, K)
    dv = uv[..., 1][..., None] - unary.pv
    ll = unary.relative - (du ** 2 + dv ** 2) / (2.0 * unary.base_var)
    ll = np.where(np.isnan(ll), -np.inf, ll)
    k = np.argmax(ll, axis=-1)[..., None]
    pick = lambda a: np.take_along_axis(a, k, axis=-1)[..., 0]  # noqa: E731
    residual = np.stack([pick(du), pick(dv)], axis=-1)
    return residual, pick(unary.base_var), np.maximum(pick(ll), -unary.floor)


def joint_std(views: HeatmapViews, frames: np.ndarray, joints: np.ndarray, unary: PeakUnary, uv: np.ndarray,
              skeleton: Skeleton, limb_std: np.ndarray | None, parts: tuple[str, ...] = PARTS) -> np.ndarray:
    """(B, J) per-axis std of (B, J, 3) ``joints`` from the ``unary`` they were solved with; uv (B, V, J, 2)
    their projections (heatmap px); limb_std (E,) or per frame (B, E), metres, or None (no limb terms);
    parts: which of ``PARTS`` to add to the curvature (all by default; fewer for the benchmark's ablation).
    """
    B, J = joints.shape[:2]
    proj = views.project((joints[:, :, None, :] + _STEPS).reshape(B, J * 6, 3), frames).reshape(B, -1, J, 6, 2)
    jac = (proj[:, :, :, :3] - proj[:, :, :, 3:]) / (2 * _STEP_M)  # (B, V, J, 3 axes, 2 px)
    jac = np.where(np.isfinite(jac), jac, 0.0)
    residual, var, ll = view_residuals(unary, uv)
    usable = (unary.weight > 0) & np.all(np.isfinite(residual), axis=-1)
    agree = usable & (ll > -unary.floor + 1e-9)  # (B, V, J): the views the floor kept
    residual = np.where(usable[..., None], residual, 0.0)
    info = np.where(usable, unary.weight / var, 0.0)  # w_v / s_v^2 of every usable view
    chi2 = np.sum(np.where(agree, info * np.sum(residual ** 2, axis=-1), 0.0), axis=1)  # (B, J)
    dof = np.maximum(2 * np.count_nonzero(agree, axis=1) - 3, 0)
    scale = (_PSEUDO_DOF + chi2) / (_PSEUDO_DOF + dof)  # a posteriori variance factor of the 2D noise
    if "a_posteriori" not in parts:
        scale = np.ones_like(scale)
    per_view = info[..., None, None] * np.einsum("bvjax,bvjcx->bvjac", jac, jac)  # (B, V, J, 3, 3)
    hessian = np.sum(np.where(agree[..., None, None], per_view, 0.0), axis=1) / scale[..., None, None]
    hessian += _RIDGE * _EYE3
    edges, ends = _limb_ends(skeleton)
    bone = joints[:, edges[:, 1]] - joints[:, edges[:, 0]]  # (B, E, 3)
    length = np.linalg.norm(bone, axis=-1)
    if limb_std is not None and len(edges):
        hessian += _limb_terms(bone, length, ends, limb_std)
    cov = np.linalg.inv(hessian)
    if "limb_ridge" in parts and len(edges):  # curvature at least 3 / L^2 in every direction; seen ones keep theirs
        ridge = _ridge(length, ends)
        loose = np.trace(cov, axis1=-2, axis2=-1) > 1.0 / ridge  # else every curvature is above the ridge already
        if np.any(loose):
            curvature, axes = np.linalg.eigh(hessian[loose])
            curvature = np.maximum(curvature, ridge[loose][:, None])
            hessian[loose] = np.einsum("nak,nk,nck->nac", axes, curvature, axes)
            cov[loose] = np.einsum("nak,nk,nck->nac", axes, 1.0 / curvature, axes)
    var3 = np.trace(cov, axis1=-2, axis2=-1) / 3.0
    if "rejected_views" in parts:
        var3 = var3 + _rejected_spread(hessian, per_view, jac, residual, info, var, usable, agree, unary)
    return np.sqrt(var3)


def _ridge(length: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """(B, J) 3 / L^2 with L the joint's longest limb at the estimate ((B, E) ``length``, m; (J, E) ``ends``);
    1 / m^2 for a joint without limbs.
    """
    longest = np.max(np.clip(length, *_LIMB_RANGE_M)[:, None, :] * ends, axis=-1)  # (B, J); 0 without limbs
    return np.where(longest > 0, 3.0 / np.maximum(longest, _LIMB_RANGE_M[0]) ** 2, _RIDGE)


def _limb_terms(bone: np.ndarray, length: np.ndarray, ends: np.ndarray, limb_std: np.ndarray) -> np.ndarray:
    """(B, J, 3, 3) the soft limbs' curvature u u^T / sigma_L^2, added to both ends of every limb; bone
    (B, E, 3) and its length (B, E) at the estimate, m; ends (J, E); limb_std (E,) or (B, E), m.
    """
    B, E = length.shape
    unit = bone / np.maximum(length, 1e-9)[..., None]
    sigma = np.broadcast_to(np.asarray(limb_std, dtype=np.float64), (B, E))
    term = unit[..., :, None] * (unit / sigma[..., None] ** 2)[..., None, :]
    return (ends @ term.reshape(B, E, 9)).reshape(B, -1, 3, 3)


def _rejected_spread(hessian: np.ndarray, per_view: np.ndarray, jac: np.ndarray, residual: np.ndarray,
                     info: np.ndarray, var: np.ndarray, usable: np.ndarray, agree: np.ndarray,
                     unary: PeakUnary) -> np.ndarray:
    """(B, J) per-axis variance added by the views the floor rejected: each one's Gauss-Newton step
    towards its peak, squared, times the posterior odds of the hypothesis that it is right.
    """
    out = np.zeros(hessian.shape[:2])
    b, v, j = np.nonzero(usable & ~agree)  # the (frame, view, joint) entries the floor left out: few
    if not len(b):
        return out
    gradient = -np.einsum("n,nax,nx->na", info[b, v, j], jac[b, v, j], residual[b, v, j])  # towards its peak
    step = np.linalg.solve(hessian[b, j] + per_view[b, v, j], gradient[..., None])[..., 0]  # (n, 3)
    before = residual[b, :, j]  # (n, V, 2): every view of that joint
    after = before + np.einsum("niax,na->nix", jac[b, :, j], step)
    weight, variance = np.where(usable[b, :, j], unary.weight[b, :, j], 0.0), var[b, :, j]

    def score(r: np.ndarray) -> np.ndarray:  # the unary's robust sum over the joint's usable views
        return np.sum(weight * np.maximum(-np.sum(r ** 2, axis=-1) / (2.0 * variance), -unary.floor), axis=-1)

    odds = _REJECTED_ODDS * np.exp(-np.maximum(score(before) - score(after), 0.0))
    np.add.at(out, (b, j), odds / (1.0 + odds) * np.sum(step ** 2, axis=-1) / 3.0)
    return out
