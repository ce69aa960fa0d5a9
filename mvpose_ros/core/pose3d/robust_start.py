"""Where the evidence is: robust triangulation of the heatmaps' strongest peaks, and the frame's 2D noise.

``robust_peaks`` triangulates every joint from the strongest peak of each usable view with an
exhaustive RANSAC over view pairs (MSAC cost, inlier threshold ``threshold_share`` of the heatmap side,
about 20 image px on H36M crops), then re-triangulates from the inliers (confidence-weighted linear
triangulation, 3x3 normal equations of unit-norm DLT rows: a few array calls, no SVD) and re-selects
them once. The RPSM takes the result as its root and as one candidate per joint; it is a
candidate, not an answer: the skeleton and the full unary decide. The inliers' reprojection residuals
give the frame's 2D noise (heatmap px), which sets how sharp the unary is.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from mvpose_ros.core.heatmaps.peaks import MapPeaks
from mvpose_ros.core.heatmaps.views import HeatmapViews
from mvpose_ros.core.pose3d import compiled
from mvpose_ros.core.pose3d.limb_online import row_nanmedian

__all__ = ["RobustStart", "robust_peaks", "pixels_per_metre"]

_DEFAULT_NOISE_PX = 0.5  # a frame without two agreeing views on any joint
_MIN_NOISE_PX = 0.05  # exact detections: keeps the unary finite


@dataclass(frozen=True)
class RobustStart:
    """Robustly triangulated joints of a batch.

    points (B, J, 3) metres, NaN with fewer than 2 agreeing views; support (B, J) agreeing views;
    inliers (B, V, J); noise (B,) heatmap px, the frame's 2D noise std.
    """

    points: np.ndarray
    support: np.ndarray
    inliers: np.ndarray
    noise: np.ndarray

    def root(self, joint: int) -> np.ndarray:
        """(B, 3) the triangulated ``joint``, else the median of the frame's triangulated joints, else NaN."""
        root = self.points[:, joint].copy()
        lost = ~np.all(np.isfinite(root), axis=-1)
        if np.any(lost):
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                root[lost] = np.nanmedian(self.points[lost], axis=1)
        return root


def _errors(views: HeatmapViews, frames: np.ndarray, points: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(B, V, N) heatmap-px distance of (B, N, 3) points' projections to (B, V, N, 2) observations (inf: none)."""
    proj = views.project(np.nan_to_num(points, nan=0.0), frames)
    err = np.hypot(proj[..., 0] - uv[..., 0], proj[..., 1] - uv[..., 1])
    bad = ~np.isfinite(err) | ~np.all(np.isfinite(points), axis=-1)[:, None, :]
    return np.where(bad, np.inf, err)


def _view_normals(ideal: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(B, V, J, 4, 4) each view's normal matrix A^T A of its two unit-norm DLT rows (0 where NaN)."""
    u, v = ideal[..., 0][..., None], ideal[..., 1][..., None]  # (B, V, J, 1)
    P3 = P[:, :, None, 2, :]  # (B, V, 1, 4)
    rows = np.stack([u * P3 - P[:, :, None, 0, :], v * P3 - P[:, :, None, 1, :]], axis=-2)  # (B, V, J, 2, 4)
    rows = np.nan_to_num(rows / np.maximum(np.linalg.norm(rows, axis=-1, keepdims=True), 1e-12))
    return np.einsum("bvjri,bvjrk->bvjik", rows, rows)


def _solve_normals(pair: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """(..., 3) points from (..., 4, 4) summed normal matrices; NaN where ``usable`` (...) is False."""
    system = np.where(usable[..., None, None], pair[..., :3, :3], np.eye(3))
    with np.errstate(invalid="ignore", divide="ignore"):
        try:
            points = np.linalg.solve(system, -pair[..., :3, 3:])[..., 0]
        except np.linalg.LinAlgError:  # a degenerate pair (parallel rays): one point at a time
            points = np.stack([np.linalg.lstsq(a, -b, rcond=None)[0][:, 0] for a, b in
                               zip(system.reshape(-1, 3, 3), pair[..., :3, 3:].reshape(-1, 3, 1))]).reshape(
                system.shape[:-1])
    return np.where(usable[..., None], points, np.nan)


def _pair_hypotheses(normal: np.ndarray, weight: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(B, H, J, 3) two-view points of every view pair from (B, V, J, 4, 4) ``_view_normals``: linear
    triangulation by the 3x3 normal equations.

    Only picks inliers (the final points are ``triangulate_dlt``'s), so unit-norm rows and no SVD: about
    ten array calls for all pairs, joints and frames. NaN where a view of the pair is unusable.
    """
    usable = (weight[:, pairs[:, 0]] > 0) & (weight[:, pairs[:, 1]] > 0)  # (B, H, J)
    return _solve_normals(normal[:, pairs[:, 0]] + normal[:, pairs[:, 1]], usable)


def _normal_points(normal: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(B, J, 3) weighted normal-equation points of all views with weight (B, V, J) > 0 (>= 2 needed)."""
    return _solve_normals(np.einsum("bvj,bvjik->bjik", weight, normal), np.count_nonzero(weight > 0, axis=1) >= 2)


def robust_peaks(views: HeatmapViews, frames: np.ndarray, peaks: MapPeaks, usable: np.ndarray, size: int,
                 threshold_share: float = 0.05) -> RobustStart:
    """Robust triangulation of (B, V, J) maps' strongest peaks (see the module docstring).

    usable : (B, V, J) 1/0; size : the heatmaps' larger side, px (sets the inlier threshold).
    """
    weight = np.asarray(usable, np.float64) * np.clip(peaks.height[..., 0], 0.0, 1.0)  # (B, V, J)
    uv = np.where((weight > 0)[..., None], peaks.uv[..., 0, :], np.nan)
    B, V, J = weight.shape
    threshold = threshold_share * size
    rig = views.compiled_rig
    if rig is not None and compiled.ready("robust_points"):  # undistortion included
        affine = None if views.identity else views.affines(frames)
        points, inliers, err = compiled.robust_points(np.nan_to_num(uv), weight, threshold, rig, affine)
        return _start(points, inliers, err)
    normal = _view_normals(views.ideal_image_points(uv, frames), views.projection_matrices(frames))
    pairs = np.array(list(combinations(range(V), 2)), dtype=np.intp).reshape(-1, 2)  # (H, 2)
    hypotheses = _pair_hypotheses(normal, weight, pairs)  # (B, H, J, 3)
    err = _errors(views, frames, hypotheses.reshape(B, -1, 3), np.tile(uv, (1, 1, len(pairs), 1)))
    err = err.reshape(B, V, len(pairs), J)
    cost = np.sum(np.minimum(err, threshold) ** 2, axis=1)  # (B, H, J)
    cost = np.where(np.all(np.isfinite(hypotheses), axis=-1), cost, np.inf)
    best = np.argmin(cost, axis=1)  # (B, J)
    inliers = np.take_along_axis(err, best[:, None, None, :], axis=2)[:, :, 0] < threshold  # (B, V, J)
    points = _normal_points(normal, weight * inliers)  # only re-selects the inliers
    err = _errors(views, frames, points, uv)
    again = (weight > 0) & (err < threshold)
    grow = (np.count_nonzero(again, axis=1) >= np.count_nonzero(inliers, axis=1))[:, None, :]
    inliers = np.where(grow, again, inliers)
    points = _normal_points(normal, weight * inliers)
    err = _errors(views, frames, points, uv)
    inliers &= np.all(np.isfinite(points), axis=-1)[:, None, :] & np.isfinite(err)
    return _start(points, inliers, err)


def _start(points: np.ndarray, inliers: np.ndarray, err: np.ndarray) -> RobustStart:
    """The ``RobustStart`` of triangulated points, their inliers and their residuals (B, V, J) heatmap px."""
    B = points.shape[0]
    support = np.count_nonzero(inliers, axis=1)
    # Robust scale: a 2D residual is sigma^2 chi^2_2 (median 2 ln 2), shrunk by the 3 fitted coordinates.
    counted = inliers & (support >= 2)[:, None, :]
    n = np.maximum(support[:, None, :], 2)
    shrink = np.where(counted, (2.0 * n - 3.0) / (2.0 * n), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        scaled = np.where(counted, err ** 2 / shrink, np.nan).reshape(B, -1)
        noise = np.sqrt(row_nanmedian(scaled) / (2.0 * np.log(2.0)))
    noise = np.where(np.isfinite(noise), np.maximum(noise, _MIN_NOISE_PX), _DEFAULT_NOISE_PX)
    return RobustStart(points, support, inliers, noise)


def pixels_per_metre(views: HeatmapViews, frames: np.ndarray, centre: np.ndarray, step: float = 0.05) -> np.ndarray:
    """(B, V) heatmap pixels per metre around (B, 3) ``centre``: the mean image of three axis steps."""
    offsets = np.vstack([np.zeros(3), step * np.eye(3)])
    uv = views.project(centre[:, None, :] + offsets, frames)  # (B, V, 4, 2)
    du, dv = uv[:, :, 1:, 0] - uv[:, :, :1, 0], uv[:, :, 1:, 1] - uv[:, :, :1, 1]
    scale = np.mean(np.sqrt(du * du + dv * dv), axis=-1) / step  # (B, V)
    finite = np.isfinite(scale)
    if finite.all():
        return scale
    return np.where(finite, scale, np.nanmedian(np.where(finite, scale, np.nan)))
