"""Multi-view triangulation: batched linear DLT, view-rejecting RANSAC, Gauss-Newton refinement.

Shapes: ``(..., V, N, 2)`` pixels (leading dims, views, points, xy) in, ``(..., N, 3)`` world
points (metres) out. A view is missing for a point where its pixel is NaN or its confidence is
not > 0; a point with fewer than ``min_views`` usable views comes out NaN.

The DLT does not enforce cheirality: with noisy or inconsistent input it may return a point
behind a camera. ``triangulate_robust`` only keeps hypotheses that reproject in front of the
cameras that vote for them (a point behind a camera projects to NaN, so it gets no inliers).
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError

__all__ = [
    "triangulate_dlt",
    "triangulate",
    "triangulate_robust",
    "reprojection_errors",
    "refine_points",
    "DEFAULT_THRESHOLD_PX",
]

#: Reprojection error (observed pixels) under which a view counts as an inlier in ``triangulate_robust``.
DEFAULT_THRESHOLD_PX = 20.0

_FD_STEP_M = 1e-6  # finite-difference step for the refinement Jacobian (metres)


def _as_points(points: object, name: str, last: int, min_ndim: int) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim < min_ndim or array.shape[-1] != last:
        raise MvposeError(
            f"argument '{name}' must have shape (..., {'V, ' if min_ndim == 3 else ''}N, {last}), got {array.shape}"
        )
    return array


def _check_min_views(min_views: int) -> int:
    if int(min_views) != min_views or min_views < 2:
        raise MvposeError(f"argument 'min_views' must be an integer >= 2, got {min_views!r}")
    return int(min_views)


def _view_weights(points_2d: np.ndarray, confidences: object | None) -> np.ndarray:
    """(..., V, N) weights: confidence where the view is usable, 0 where it is missing."""
    finite = np.all(np.isfinite(points_2d), axis=-1)
    if confidences is None:
        return finite.astype(np.float64)
    conf = np.asarray(confidences, dtype=np.float64)
    try:
        conf = np.broadcast_to(conf, points_2d.shape[:-1])
    except ValueError as exc:
        raise MvposeError(
            f"argument 'confidences' must have shape (..., V, N) = {points_2d.shape[:-1]}, got {conf.shape}"
        ) from exc
    usable = finite & np.isfinite(conf) & (conf > 0)
    return np.where(usable, conf, 0.0)


def _check_rig(points_2d: np.ndarray, rig: CameraRig) -> None:
    if not isinstance(rig, CameraRig):
        raise MvposeError(f"argument 'rig' must be a CameraRig, got {type(rig).__name__}")
    if points_2d.shape[-3] != len(rig):
        raise MvposeError(
            f"argument 'points_2d' has {points_2d.shape[-3]} views (axis -3) but 'rig' has {len(rig)} cameras"
        )


def _leading_shape(shape: tuple[int, ...], name: str, points_2d_shape: tuple[int, ...]) -> tuple[int, ...]:
    """Broadcast an argument's leading dims with those of 'points_2d', or raise naming the argument."""
    try:
        return np.broadcast_shapes(shape, points_2d_shape)
    except ValueError as exc:
        raise MvposeError(
            f"argument '{name}' leading shape {shape} does not broadcast with 'points_2d' leading shape "
            f"{points_2d_shape}"
        ) from exc


def _check_points_pair(
    points_3d: object, points_2d: object, rig: CameraRig
) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """Validate (..., N, 3) points against (..., V, N, 2) observations; returns both and the leading shape."""
    points_3d = _as_points(points_3d, "points_3d", 3, 2)
    points_2d = _as_points(points_2d, "points_2d", 2, 3)
    _check_rig(points_2d, rig)
    if points_3d.shape[-2] != points_2d.shape[-2]:
        raise MvposeError(
            f"argument 'points_3d' has {points_3d.shape[-2]} points but 'points_2d' has {points_2d.shape[-2]}"
        )
    return points_3d, points_2d, _leading_shape(points_3d.shape[:-2], "points_3d", points_2d.shape[:-3])


def _conditioned(points_2d: np.ndarray, projections: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rescale P so its depth row has unit norm, and move pixels to principal-point-centred, focal-scaled units.

    Then ``row . X`` is (camera depth) x (pixel error / f): every view in the same units, SVD entries near 1.
    K is read off ``M M^T = K K^T`` (M = P[:, :3] scaled), so no decomposition is needed.
    """
    scale = np.linalg.norm(projections[..., 2, :3], axis=-1)[..., None, None]
    P = projections / np.where(scale > 0, scale, 1.0)
    KKt = np.einsum("...ij,...kj->...ik", P[..., :3], P[..., :3])
    centre = KKt[..., :2, 2]  # (..., V, 2) principal point
    focal = np.sqrt(np.maximum(KKt[..., 0, 0] - centre[..., 0] ** 2, 0.0))
    f = np.mean(focal, axis=-1, keepdims=True)[..., None, None]  # (..., 1, 1, 1): one scale for all views
    f = np.where(f > 0, f, 1.0)  # keeps pixel errors comparable across views
    T = np.zeros(P.shape[:-2] + (3, 3))
    T[..., 0, 0] = T[..., 1, 1] = 1.0
    T[..., :2, 2] = -centre
    T = T / f
    T[..., 2, 2] = 1.0
    return (points_2d - centre[..., :, None, :]) / f, T @ P


def _system(uv: np.ndarray, P: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The stacked weighted DLT rows: (..., V, N, 2) pixels, (..., V, 3, 4) P, (..., V, N) -> (..., N, 2V, 4)."""
    Pb = P[..., :, None, :, :]  # (..., V, 1, 3, 4)
    rows = np.stack([uv[..., 0:1] * Pb[..., 2, :] - Pb[..., 0, :],
                     uv[..., 1:2] * Pb[..., 2, :] - Pb[..., 1, :]], axis=-2)  # (..., V, N, 2, 4)
    rows = np.moveaxis(rows * weights[..., None, None], -4, -3)  # (..., N, V, 2, 4)
    return rows.reshape(rows.shape[:-3] + (-1, 4))


def _rough_points(A: np.ndarray) -> np.ndarray:
    """(..., N, 2V, 4) -> (..., N, 3): least squares with the homogeneous coordinate fixed to 1.

    Closed-form 3x3 normal equations (no per-point SVD); used for depths and RANSAC hypotheses.
    """
    M, b = A[..., :3], A[..., 3]
    G = np.einsum("...ki,...kj->...ij", M, M)
    ridge = 1e-12 * np.trace(G, axis1=-2, axis2=-1)[..., None, None] + 1e-300
    return np.linalg.solve(G + ridge * np.eye(3), -np.einsum("...ki,...k->...i", M, b)[..., None])[..., 0]


def _dlt(
    points_2d: np.ndarray, projections: np.ndarray, weights: np.ndarray, min_views: int, svd: bool = True
) -> np.ndarray:
    """Weighted DLT on validated arrays; see ``triangulate_dlt``.

    ``svd=False`` solves the reweighted system by the 3x3 normal equations instead (a few times
    faster, same accuracy away from points at infinity): enough for RANSAC hypotheses.
    """
    usable = weights > 0
    uv, P = _conditioned(np.where(usable[..., None], points_2d, 0.0), projections)  # no NaN into the SVD
    # A view's algebraic residual is depth x pixel error: divide by each view's depth at a first
    # estimate (iterative linear triangulation) so near and far views count by their pixels.
    rough = _rough_points(_system(uv, P, weights))
    depth = np.abs(np.einsum("...vk,...nk->...vn", P[..., 2, :3], rough) + P[..., 2, 3:])
    floor = 1e-6 * np.max(depth, axis=-2, keepdims=True)
    reweighted = weights / np.maximum(depth, np.where(floor > 0, floor, 1.0))
    reweighted = np.where(np.isfinite(reweighted), reweighted, weights)
    if svd:
        h = np.linalg.svd(_system(uv, P, reweighted), full_matrices=False)[2][..., -1, :]  # (..., N, 4)
        with np.errstate(divide="ignore", invalid="ignore"):
            points = h[..., :3] / h[..., 3:]
    else:
        points = _rough_points(_system(uv, P, reweighted))
    enough = np.count_nonzero(usable, axis=-2) >= min_views  # (..., N)
    return np.where((enough & np.all(np.isfinite(points), axis=-1))[..., None], points, np.nan)


def triangulate_dlt(
    points_2d: np.ndarray,
    projections: np.ndarray,
    confidences: np.ndarray | None = None,
    min_views: int = 2,
) -> np.ndarray:
    """Linear (DLT) triangulation of ideal-pinhole pixels, batched over all leading dims and points.

    Each view adds two rows ``u P3 - P1``, ``v P3 - P2`` (after scaling P to a unit depth row and
    centring/scaling pixels for conditioning), times the view's confidence; the point is the
    smallest right singular vector. Each view's rows are first divided by its depth at a quick
    inhomogeneous estimate, so the algebraic error approximates the pixel error (as in iterative
    linear triangulation). Unit-norm rows would instead weight views by where the point falls in
    the image and by the world origin (4 H36M views, 5 px noise: 29.3 mm MPJPE against 26.6 mm).

    points_2d : (..., V, N, 2) undistorted pixels; NaN marks a missing view.
    projections : (V, 3, 4) or (..., V, 3, 4) linear projection matrices (broadcast with the
        leading dims of ``points_2d``, e.g. (F, V, 3, 4) for per-frame cameras).
    confidences : (..., V, N) weights, or None for all 1; a value <= 0 or NaN drops the view.
    min_views : fewest usable views for a result (>= 2).
    Returns (..., N, 3) points (units of the projections' translation, metres here); NaN where
    fewer than ``min_views`` views are usable. Cheirality is not checked (see module docstring).
    Raises MvposeError on a malformed argument (naming it).
    """
    min_views = _check_min_views(min_views)
    points_2d = _as_points(points_2d, "points_2d", 2, 3)
    projections = np.asarray(projections, dtype=np.float64)
    if projections.ndim < 3 or projections.shape[-2:] != (3, 4):
        raise MvposeError(f"argument 'projections' must have shape (..., V, 3, 4), got {projections.shape}")
    if projections.shape[-3] != points_2d.shape[-3]:
        raise MvposeError(
            f"argument 'projections' has {projections.shape[-3]} views but 'points_2d' has {points_2d.shape[-3]}"
        )
    lead = _leading_shape(projections.shape[:-3], "projections", points_2d.shape[:-3])
    if not np.all(np.isfinite(projections)):
        raise MvposeError("argument 'projections' holds non-finite values")
    weights = _view_weights(points_2d, confidences)
    V, N = points_2d.shape[-3:-1]
    if V < min_views or N == 0:
        return np.full(lead + (N, 3), np.nan)
    points_2d = np.broadcast_to(points_2d, lead + (V, N, 2))
    weights = np.broadcast_to(weights, lead + (V, N))
    return _dlt(points_2d, projections, weights, min_views)


def _undistort(points_2d: np.ndarray, rig: CameraRig) -> np.ndarray:
    """(..., V, N, 2) observed pixels -> ideal-pinhole pixels of each view."""
    return np.moveaxis(rig.undistort_points(np.moveaxis(np.asarray(points_2d, dtype=np.float64), -3, 0)), 0, -3)


def _project_all(points_3d: np.ndarray, rig: CameraRig) -> np.ndarray:
    """(..., N, 3) world points -> (..., V, N, 2) pixels through each camera's full model."""
    return np.stack([cam.project(points_3d) for cam in rig], axis=-3)


def triangulate(
    points_2d: np.ndarray,
    rig: CameraRig,
    confidences: np.ndarray | None = None,
    min_views: int = 2,
    refine_iterations: int = 0,
) -> np.ndarray:
    """Triangulate observed (distorted) pixels seen by ``rig``: undistort, then DLT.

    points_2d : (..., V, N, 2) observed pixels, V == len(rig); NaN marks a missing view.
    confidences : (..., V, N) or None; see ``triangulate_dlt``.
    refine_iterations : Gauss-Newton steps on the reprojection error afterwards (0: none; see
        ``refine_points``).
    Returns (..., N, 3) world points, metres; NaN where fewer than ``min_views`` views are usable.
    Raises MvposeError on a malformed argument.
    """
    points_2d = _as_points(points_2d, "points_2d", 2, 3)
    _check_rig(points_2d, rig)
    points = triangulate_dlt(_undistort(points_2d, rig), rig.projection_matrices, confidences, min_views)
    if refine_iterations:
        points = refine_points(points, points_2d, rig, confidences, iterations=refine_iterations)
    return points


def reprojection_errors(points_3d: np.ndarray, points_2d: np.ndarray, rig: CameraRig) -> np.ndarray:
    """Pixel distance between each 3D point's projection (full camera model) and its observation.

    points_3d : (..., N, 3) world metres; points_2d : (..., V, N, 2) observed pixels (the leading
    dims broadcast). Returns (..., V, N) pixels; NaN where either side is NaN or the point is at
    or behind that camera. Raises MvposeError on malformed shapes.
    """
    points_3d, points_2d, _ = _check_points_pair(points_3d, points_2d, rig)
    return np.linalg.norm(_project_all(points_3d, rig) - points_2d, axis=-1)


def triangulate_robust(
    points_2d: np.ndarray,
    rig: CameraRig,
    confidences: np.ndarray | None = None,
    threshold_px: float = DEFAULT_THRESHOLD_PX,
    min_views: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate while rejecting views whose detection disagrees with the others (exhaustive RANSAC).

    Every view pair is a hypothesis, triangulated for all points at once (normal equations, not SVD:
    it only has to pick inliers); each hypothesis is scored
    by its truncated squared reprojection error over all views (MSAC), the best one per point picks
    the inlier views (error < ``threshold_px``), and the point is re-triangulated from them
    (confidence-weighted), then inliers are re-selected once against that point. V choose 2 pairs,
    so meant for small rigs. With V == 2 nothing can be outvoted: a pair that disagrees by more
    than the threshold gives NaN.

    points_2d : (..., V, N, 2) observed pixels; confidences : (..., V, N) or None.
    threshold_px : inlier threshold in observed pixels (> 0).
    Returns (points (..., N, 3) metres, inliers (..., V, N) bool; all False where the point is NaN).
    Raises MvposeError on a malformed argument.
    """
    min_views = _check_min_views(min_views)
    points_2d = _as_points(points_2d, "points_2d", 2, 3)
    _check_rig(points_2d, rig)
    if not np.isfinite(threshold_px) or threshold_px <= 0:
        raise MvposeError(f"argument 'threshold_px' must be a positive number, got {threshold_px!r}")
    weights = _view_weights(points_2d, confidences)
    usable = weights > 0
    ideal = _undistort(points_2d, rig)
    P = rig.projection_matrices
    V = len(rig)
    pairs = np.array(list(combinations(range(V), 2)), dtype=np.intp).reshape(-1, 2)  # (H, 2)
    if V < min_views or len(pairs) == 0:
        return np.full(points_2d.shape[:-3] + points_2d.shape[-2:-1] + (3,), np.nan), np.zeros_like(usable)

    # Hypotheses: (..., H, 2, N, 2) pixels with (H, 2, 3, 4) projections -> (..., H, N, 3).
    pair_uv = np.take(ideal, pairs, axis=-3)
    pair_w = np.take(usable, pairs, axis=-2).astype(np.float64)
    hypotheses = _dlt(pair_uv, P[pairs], pair_w, 2, svd=False)

    proj = np.stack([cam.project(hypotheses) for cam in rig], axis=-4)  # (..., V, H, N, 2)
    err = np.linalg.norm(proj - points_2d[..., None, :, :], axis=-1)  # (..., V, H, N)
    err = np.where(usable[..., None, :] & np.isfinite(err), err, np.inf)
    cost = np.sum(np.minimum(err, threshold_px) ** 2, axis=-3)  # (..., H, N)
    cost = np.where(np.all(np.isfinite(hypotheses), axis=-1), cost, np.inf)
    best = np.argmin(cost, axis=-2)  # (..., N)
    best_err = np.take_along_axis(err, best[..., None, None, :], axis=-2)[..., 0, :]  # (..., V, N)
    inliers = best_err < threshold_px

    points = _dlt(ideal, P, weights * inliers, min_views)
    # One local-optimisation pass: re-select inliers against the better point, keep it if no smaller.
    again = usable & (np.linalg.norm(_project_all(points, rig) - points_2d, axis=-1) < threshold_px)
    grow = (np.count_nonzero(again, axis=-2) >= np.count_nonzero(inliers, axis=-2))[..., None, :]
    inliers = np.where(grow, again, inliers)
    points = _dlt(ideal, P, weights * inliers, min_views)
    inliers &= np.all(np.isfinite(points), axis=-1)[..., None, :]
    return points, inliers


def refine_points(
    points_3d: np.ndarray,
    points_2d: np.ndarray,
    rig: CameraRig,
    confidences: np.ndarray | None = None,
    iterations: int = 3,
) -> np.ndarray:
    """Gauss-Newton on the confidence-weighted squared reprojection error through the full camera model.

    The Jacobian is a central finite difference of ``Camera.project`` (so every distortion model
    works); a step is kept only for points whose cost drops. Starts from e.g. a DLT result.

    points_3d : (..., N, 3) world metres; points_2d : (..., V, N, 2) observed pixels;
    confidences : (..., V, N) or None. NaN points stay NaN.
    Returns (..., N, 3) refined points. Raises MvposeError on malformed arguments.
    """
    points_3d, points_2d, lead = _check_points_pair(points_3d, points_2d, rig)
    if int(iterations) != iterations or iterations < 0:
        raise MvposeError(f"argument 'iterations' must be an integer >= 0, got {iterations!r}")
    w = _view_weights(points_2d, confidences) ** 2  # rows scaled by confidence -> squares in the cost
    used = w[..., None] > 0
    obs = np.where(used, points_2d, 0.0)
    x = np.broadcast_to(points_3d, lead + points_3d.shape[-2:])
    valid = np.all(np.isfinite(x), axis=-1)
    x = np.where(valid[..., None], x, 0.0)

    def residuals(p: np.ndarray) -> np.ndarray:
        """(..., V, N, 2): 0 for unused views, NaN where a used view sees the point behind it."""
        return np.where(used, _project_all(p, rig) - obs, 0.0)

    def cost_of(r: np.ndarray) -> np.ndarray:
        cost = np.sum(w * np.sum(r * r, axis=-1), axis=-2)  # (..., N)
        return np.where(np.isfinite(cost), cost, np.inf)  # never step behind a camera

    r = residuals(x)
    cost = cost_of(r)
    for _ in range(int(iterations)):
        J = np.stack([residuals(x + s) - residuals(x - s) for s in np.eye(3) * _FD_STEP_M], axis=-1)
        J = np.nan_to_num(J / (2 * _FD_STEP_M), nan=0.0, posinf=0.0, neginf=0.0)  # (..., V, N, 2, 3)
        JtW = J * w[..., None, None]
        H = np.einsum("...vnki,...vnkj->...nij", JtW, J)
        g = np.einsum("...vnki,...vnk->...ni", JtW, np.nan_to_num(r, nan=0.0))
        H = H + np.eye(3) * (1e-9 * np.trace(H, axis1=-2, axis2=-1)[..., None, None] + 1e-12)
        trial = x - np.linalg.solve(H, g[..., None])[..., 0]
        r_trial = residuals(trial)
        cost_trial = cost_of(r_trial)
        better = cost_trial < cost
        x = np.where(better[..., None], trial, x)
        r = np.where(better[..., None, :, None], r_trial, r)
        cost = np.where(better, cost_trial, cost)
    return np.where(valid[..., None], x, np.nan)
