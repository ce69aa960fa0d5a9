"""Epipolar geometry between the heatmap grids of two calibrated views, precomputed for fusion.

Conventions: a heatmap of shape (h, w) is flattened row-major, pixel index ``row * w + col``, pixel
centre (x, y) = (col, row). Cameras are the cameras *of the heatmap grid* (``Camera.scaled`` or
``Camera.with_affine`` of the image camera), so K maps to heatmap pixels.

Distortion is handled exactly rather than by dropping it: epipolar geometry holds between
ideal-pinhole pixels, so a heatmap pixel of view u is first undistorted, its epipolar line is
drawn in view v's ideal-pinhole pixels, and sample points on that line are distorted back into v's
heatmap grid before sampling (the line becomes the true curve). Distances to a line are measured in
v's ideal-pinhole pixels. The whole line is used (as in the paper), also the part of it that lies
behind one of the cameras.

Operator orientation follows the official fusion code: a matrix for the pair (u, v) is (HW_v, HW_u),
source pixels of view v by target pixels of view u, applied as ``heatmap_v_flat @ M``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.errors import MvposeError

__all__ = [
    "pixel_grid",
    "fundamental_matrix",
    "epipolar_lines",
    "EpipolarSamples",
    "default_num_samples",
    "epipolar_samples",
    "epipolar_matrix",
    "epipolar_operator",
    "epipolar_band",
    "ideal_grid",
    "epipolar_band_mask",
]

_BLOCK = 2_000_000  # distances (target x source pixels) measured at once: 16 MB of float64


def pixel_grid(width: int, height: int) -> np.ndarray:
    """(height * width, 2) pixel centres (x, y), row-major."""
    ys, xs = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    return np.stack([xs.ravel(), ys.ravel()], axis=-1)


def fundamental_matrix(P_u: np.ndarray, P_v: np.ndarray) -> np.ndarray:
    """(3, 3) F with ``x_v^T F x_u = 0`` for ideal-pinhole pixels, from (3, 4) projection matrices.

    F = [e_v]_x P_v P_u^+, e_v = P_v C_u the epipole (image of u's centre in v). Scale arbitrary.
    """
    P_u, P_v = np.asarray(P_u, dtype=np.float64), np.asarray(P_v, dtype=np.float64)
    centre_u = np.linalg.svd(P_u)[2][-1]  # null vector: homogeneous camera centre
    e = P_v @ centre_u
    cross = np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])
    F = cross @ P_v @ np.linalg.pinv(P_u)
    return F / np.linalg.norm(F)


def _check_pair(cam_u: Camera, cam_v: Camera) -> None:
    if np.allclose(cam_u.center, cam_v.center, atol=1e-9):
        raise MvposeError(f"cameras '{cam_u.name}' and '{cam_v.name}' share a centre: no epipolar geometry")


def epipolar_lines(cam_u: Camera, cam_v: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Epipolar lines in v's ideal-pinhole pixels of every heatmap pixel of u.

    Returns (lines (HW_u, 3) as (a, b, c) with a^2 + b^2 = 1 and ``a x + b y + c = 0``,
    valid (HW_u,) bool; False where the pixel is u's epipole and has no line).
    """
    _check_pair(cam_u, cam_v)
    F = fundamental_matrix(cam_u.projection_matrix, cam_v.projection_matrix)
    ideal = cam_u.undistort_points(pixel_grid(cam_u.width, cam_u.height))
    lines = np.concatenate([ideal, np.ones((len(ideal), 1))], axis=1) @ F.T
    norm = np.hypot(lines[:, 0], lines[:, 1])
    valid = norm > 1e-12 * np.abs(lines[:, 2]).max()
    return lines / np.where(valid, norm, 1.0)[:, None], valid


def _ideal_bounds(cam: Camera) -> tuple[float, float, float, float]:
    """Bounding box (x0, x1, y0, y1) in ideal-pinhole pixels of the image border, one pixel wider."""
    w, h = cam.width, cam.height
    xs, ys = np.linspace(-0.5, w - 0.5, 4 * w + 1), np.linspace(-0.5, h - 0.5, 4 * h + 1)
    border = np.concatenate([
        np.stack([xs, np.full_like(xs, -0.5)], -1), np.stack([xs, np.full_like(xs, h - 0.5)], -1),
        np.stack([np.full_like(ys, -0.5), ys], -1), np.stack([np.full_like(ys, w - 0.5), ys], -1),
    ])
    ideal = cam.undistort_points(border)
    return ideal[:, 0].min() - 1, ideal[:, 0].max() + 1, ideal[:, 1].min() - 1, ideal[:, 1].max() + 1


def _clip_lines(lines: np.ndarray, bounds: tuple[float, float, float, float]) -> tuple[np.ndarray, ...]:
    """Segment of each line inside the box: (origin (N, 2), direction (N, 2), t0 (N,), t1 (N,))."""
    a, b, c = lines[:, 0], lines[:, 1], lines[:, 2]
    origin = -c[:, None] * np.stack([a, b], -1)
    direction = np.stack([-b, a], -1)
    t0, t1 = np.full(len(lines), -np.inf), np.full(len(lines), np.inf)
    for axis, (lo, hi) in enumerate((bounds[:2], bounds[2:])):
        d, o = direction[:, axis], origin[:, axis]
        flat = np.abs(d) < 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo - o) / d, (hi - o) / d
        inside = (o >= lo) & (o <= hi)
        t0 = np.where(flat, np.where(inside, t0, np.inf), np.maximum(t0, np.minimum(ta, tb)))
        t1 = np.where(flat, np.where(inside, t1, -np.inf), np.minimum(t1, np.maximum(ta, tb)))
    return origin, direction, t0, t1


@dataclass(frozen=True)
class EpipolarSamples:
    """K samples along the epipolar line in v of every heatmap pixel of u.

    uv (HW_u, K, 2) float32 positions in v's heatmap pixels (0 where invalid); valid (HW_u, K)
    bool, the sample lies in v's heatmap; spacing (HW_u,) float32, distance between samples in
    v's ideal pixels (the line-integral step).
    """

    uv: torch.Tensor
    valid: torch.Tensor
    spacing: torch.Tensor


def default_num_samples(cam: Camera) -> int:
    """About one sample per heatmap pixel along the longest line (the diagonal)."""
    return int(np.ceil(np.hypot(cam.width, cam.height))) + 1


def epipolar_samples(cam_u: Camera, cam_v: Camera, num_samples: int | None = None) -> EpipolarSamples:
    """Sample positions along epipolar lines, vectorized over pixels and samples (see the class).

    ``num_samples`` defaults to ``default_num_samples(cam_v)``.
    """
    K = num_samples or default_num_samples(cam_v)
    if K < 1:
        raise MvposeError(f"parameter 'num_samples' must be positive, got {K}")
    lines, ok = epipolar_lines(cam_u, cam_v)
    origin, direction, t0, t1 = _clip_lines(lines, _ideal_bounds(cam_v))
    ok &= t1 > t0
    length = np.where(ok, t1 - t0, 0.0)
    t = np.where(ok, t0, 0.0)[:, None] + length[:, None] * ((np.arange(K) + 0.5) / K)  # (HW_u, K)
    ideal = origin[:, None, :] + t[..., None] * direction[:, None, :]
    uv = cam_v.normalized_to_pixels(cam_v.distort(cam_v.pixels_to_normalized(ideal)))
    valid = ok[:, None] & cam_v.in_image(uv)
    uv = np.where(valid[..., None], uv, 0.0)
    return EpipolarSamples(
        uv=torch.from_numpy(uv.astype(np.float32)), valid=torch.from_numpy(valid),
        spacing=torch.from_numpy((length / K).astype(np.float32)),
    )


def _bilinear_taps(uv: torch.Tensor, valid: torch.Tensor, width: int, height: int) -> tuple[torch.Tensor, ...]:
    """(..., 2) positions -> (index (..., 4) flat pixel, weight (..., 4)); zero weight off the grid."""
    base = torch.floor(uv)
    frac = uv - base
    dx, dy = torch.tensor([0, 1, 0, 1]), torch.tensor([0, 0, 1, 1])
    tx, ty = base[..., 0:1] + dx, base[..., 1:2] + dy
    wx = torch.where(dx == 1, frac[..., 0:1], 1 - frac[..., 0:1])
    wy = torch.where(dy == 1, frac[..., 1:2], 1 - frac[..., 1:2])
    inside = (tx >= 0) & (tx <= width - 1) & (ty >= 0) & (ty <= height - 1) & valid[..., None]
    index = torch.where(inside, ty * width + tx, 0).long()
    return index, torch.where(inside, wx * wy, 0.0)


def epipolar_matrix(cam_u: Camera, cam_v: Camera, num_samples: int | None = None, reduce: str = "sum") -> torch.Tensor:
    """The linear Sum (line integral, px) or Mean epipolar fusion u <- v as a dense (HW_v, HW_u) matrix.

    Entry [q, p]: weight of v's pixel q in target pixel p; equals ``EpipolarFusion`` with the same reduce.
    """
    if reduce not in ("sum", "mean"):
        raise MvposeError(f"parameter 'reduce' must be 'sum' or 'mean' for a linear operator, got '{reduce}'")
    s = epipolar_samples(cam_u, cam_v, num_samples)
    index, weight = _bilinear_taps(s.uv, s.valid, cam_v.width, cam_v.height)
    if reduce == "sum":
        scale = s.spacing
    else:
        scale = 1.0 / s.valid.sum(1).clamp(min=1).float()
    hw_u, hw_v = index.shape[0], cam_v.width * cam_v.height
    target = torch.arange(hw_u)[:, None, None]
    flat = torch.zeros(hw_v * hw_u)  # accumulating densely beats sorting the taps
    flat.index_add_(0, (index * hw_u + target).ravel(), (weight * scale[:, None, None]).ravel())
    return flat.reshape(hw_v, hw_u)


def epipolar_operator(
    cam_u: Camera, cam_v: Camera, num_samples: int | None = None, reduce: str = "sum"
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Non-zeros of ``epipolar_matrix``: (source_index (nnz,), target_index (nnz,), value (nnz,)).

    Sorted by target, then source (the CSR order of the fusion layers).
    """
    matrix = epipolar_matrix(cam_u, cam_v, num_samples, reduce).T.contiguous()
    target, source = torch.nonzero(matrix, as_tuple=True)
    return source, target, matrix[target, source]


def epipolar_band(cam_u: Camera, cam_v: Camera, max_distance: float,
                  ideal_v: torch.Tensor | None = None) -> tuple[torch.Tensor, ...]:
    """Pairs (q in v, p in u) with q within ``max_distance`` (v's ideal px) of p's epipolar line.

    Returns (source_index (nnz,) int64 in v, target_index (nnz,) int64 in u, distance (nnz,)
    float32), sorted by target then source. ``ideal_v`` (HW_v, 3) float64 homogeneous ideal pixels of
    v's grid (``ideal_grid``) saves undistorting them again when several pairs share v. Distances are
    one float64 matmul per block of targets (a dense (block, HW_v) table; no loop over pixels).
    """
    if not max_distance > 0:
        raise MvposeError(f"parameter 'band_px' must be positive, got {max_distance}")
    lines, ok = epipolar_lines(cam_u, cam_v)
    q_h = ideal_grid(cam_v) if ideal_v is None else ideal_v
    lines_t = torch.from_numpy(np.where(ok[:, None], lines, np.nan))  # no line: NaN distances, never kept
    sources, targets, distances = [], [], []
    rows = max(1, _BLOCK // len(q_h))
    for start in range(0, len(lines), rows):
        block = (lines_t[start:start + rows] @ q_h.T).abs_()  # (rows, HW_v)
        t, s = torch.nonzero(block <= max_distance, as_tuple=True)
        sources.append(s)
        targets.append(t + start)
        distances.append(block[t, s].float())
    return torch.cat(sources), torch.cat(targets), torch.cat(distances)


def ideal_grid(cam: Camera) -> torch.Tensor:
    """(HW, 3) float64 homogeneous ideal-pinhole positions of a heatmap grid's pixel centres."""
    q = cam.undistort_points(pixel_grid(cam.width, cam.height))
    return torch.from_numpy(np.concatenate([q, np.ones((len(q), 1))], axis=1))


def epipolar_band_mask(cam_u: Camera, cam_v: Camera, band_px: float) -> torch.Tensor:
    """(HW_v, HW_u) bool: source pixel q of v lies within ``band_px`` of target pixel p's line."""
    source, target, _ = epipolar_band(cam_u, cam_v, band_px)
    mask = torch.zeros(cam_v.width * cam_v.height, cam_u.width * cam_u.height, dtype=torch.bool)
    mask[source, target] = True
    return mask
