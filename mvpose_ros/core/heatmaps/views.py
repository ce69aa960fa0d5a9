"""How world points reach each view's heatmap grid, and the per-joint unary scores of the PSM.

A ``HeatmapViews`` holds, for V views over F frames, the cameras (a ``CameraRig`` with its full lens
model, shared by all frames, or per-frame linear (F, V, 3, 4) projections) and the affine from image
pixels to heatmap pixels ((V, 2, 3) or per frame (F, V, 2, 3), e.g. one crop per frame).

Unary (``mean_heatmap``): the mean over a frame's usable views of heatmap j sampled bilinearly at the
point's projection. Outside policies, for a point whose projection misses a view's heatmap grid (or
lies behind that camera):

- ``zero`` (default): the view contributes 0 and still counts in the mean. A location that only some
  views can see scores lower; the heatmaps are taken as evidence of absence outside their grid.
- ``visible``: the mean runs over the views whose grid contains the projection; a point inside fewer
  than 2 usable views' grids scores 0 (with one view, any point on a ray through a peak would score
  as high as the true joint).

A view is unusable for joint j in a frame where its heatmap holds NaN (a missing view or detection):
it is left out of the mean under both policies.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.heatmaps.maps import apply_affine, invert_affine, sample_flat
from mvpose_ros.errors import MvposeError

if TYPE_CHECKING:
    import torch  # imported where the maps are sampled (``UnarySampler``), not with the module

__all__ = ["HeatmapViews", "OUTSIDE_POLICIES", "UnarySampler", "mean_heatmap", "usable_views"]

OUTSIDE_POLICIES = ("zero", "visible")
_MIN_VISIBLE_VIEWS = 2
_FAR_OUTSIDE = -1.0e4  # heatmap pixels: where points behind a camera are sampled (value 0)


@dataclass(frozen=True)
class HeatmapViews:
    """World -> heatmap-pixel mapping for V views over F frames (see module docstring).

    rig : cameras with their full model (image pixels), or None when ``projections`` is given.
    projections : (F or 1, V, 3, 4) linear world -> image pixel matrices, no distortion.
    image_to_heatmap : (F or 1, V, 2, 3) affines image pixels -> heatmap pixels.
    """

    rig: CameraRig | None
    projections: np.ndarray | None
    image_to_heatmap: np.ndarray
    compiled: bool = True  # numba's projection where importable (``pose3d.compiled``); False: numpy

    @classmethod
    def from_rig(cls, rig: CameraRig | list[Camera], image_to_heatmap: np.ndarray | None = None) -> HeatmapViews:
        """Views from a rig; ``image_to_heatmap`` (V or F,V, 2, 3), default identity (heatmap-grid cameras)."""
        rig = rig if isinstance(rig, CameraRig) else CameraRig(tuple(rig))
        return cls(rig, None, _affines(image_to_heatmap, len(rig)))

    @classmethod
    def from_projections(cls, projections: np.ndarray, image_to_heatmap: np.ndarray | None = None) -> HeatmapViews:
        """Views from (V, 3, 4) or (F, V, 3, 4) linear projection matrices (world -> image pixels)."""
        P = np.asarray(projections, dtype=np.float64)
        if P.ndim == 3:
            P = P[None]
        if P.ndim != 4 or P.shape[-2:] != (3, 4) or not np.all(np.isfinite(P)):
            raise MvposeError(f"field 'projections' must be finite with shape (V, 3, 4) or (F, V, 3, 4), got {P.shape}")
        return cls(None, P, _affines(image_to_heatmap, P.shape[1]))

    @property
    def num_views(self) -> int:
        return len(self.rig) if self.rig is not None else self.projections.shape[1]

    @property
    def num_frames(self) -> int | None:
        """Frames the geometry is specific to, None when it is the same for every frame."""
        counts = {a.shape[0] for a in (self.projections, self.image_to_heatmap) if a is not None and a.shape[0] > 1}
        if len(counts) > 1:
            raise MvposeError(f"per-frame cameras and heatmap affines disagree on the frame count: {sorted(counts)}")
        return counts.pop() if counts else None

    def _pick(self, array: np.ndarray, frames: np.ndarray) -> np.ndarray:
        return array[frames] if array.shape[0] > 1 else np.broadcast_to(array[0], (len(frames),) + array.shape[1:])

    def project(self, points: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """(B, M, 3) world points of frames ``frames`` (B,) -> (B, V, M, 2) heatmap pixels (NaN behind)."""
        if self.rig is not None:
            return self._project_rig(points, frames)
        P = self._pick(self.projections, frames)  # (B, V, 3, 4)
        h = np.einsum("bvij,bmj->bvmi", P[..., :3], points) + P[:, :, None, :, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = h[..., :2] / h[..., 2:]
        uv = np.where(h[..., 2:] > 0, uv, np.nan)
        if self._identity:  # heatmap-grid cameras (the graph's case): the affine is the identity
            return uv
        return apply_affine(self._pick(self.image_to_heatmap, frames), uv)

    @property
    def compiled_rig(self) -> tuple | None:
        """The rig's arrays for ``pose3d.compiled`` (None: no rig, numba missing, or ``compiled`` False)."""
        return self._compiled_rig if self.rig is not None else None

    @cached_property
    def _compiled_rig(self) -> tuple | None:
        from mvpose_ros.core.pose3d import compiled

        return compiled.rig_parameters(self.rig) if compiled.AVAILABLE and self.compiled else None

    def _project_rig(self, points: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """``project`` through the rig, mapping pixel planes (numpy is slow along a trailing axis of 2).

        With numba, one compiled loop (``pose3d.compiled.project_rig``, the same formulas).
        """
        from mvpose_ros.core.pose3d import compiled

        if self._compiled_rig is not None and compiled.ready("project_rig"):

            affine = None if self._identity else self._pick(self.image_to_heatmap, frames)
            return compiled.project_rig(self._compiled_rig, points, affine)
        B, M = points.shape[:2]
        u, v = (np.swapaxes(plane.reshape(-1, B, M), 0, 1) for plane in self.rig.project_planes(points.reshape(-1, 3)))
        if not self._identity:
            A = self._pick(self.image_to_heatmap, frames)[..., None]  # (B, V, 2, 3, 1)
            u, v = (A[:, :, 0, 0] * u + A[:, :, 0, 1] * v + A[:, :, 0, 2],
                    A[:, :, 1, 0] * u + A[:, :, 1, 1] * v + A[:, :, 1, 2])
        return np.stack([u, v], axis=-1)

    @cached_property
    def _heatmap_to_image(self) -> np.ndarray:
        return invert_affine(self.image_to_heatmap)

    @property
    def identity(self) -> bool:
        """Every image -> heatmap affine is the identity (heatmap-grid cameras)."""
        return self._identity

    def affines(self, frames: np.ndarray) -> np.ndarray:
        """(B, V, 2, 3) image -> heatmap affines of frames ``frames``."""
        return self._pick(self.image_to_heatmap, frames)

    @cached_property
    def _identity(self) -> bool:
        return bool(np.array_equal(self.image_to_heatmap, np.broadcast_to(np.eye(2, 3), self.image_to_heatmap.shape)))

    def ideal_image_points(self, uv_heatmap: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """(B, V, N, 2) heatmap pixels -> ideal-pinhole image pixels (undistorted) for DLT."""
        uv = uv_heatmap if self._identity else apply_affine(self._pick(self._heatmap_to_image, frames), uv_heatmap)
        if self.rig is not None:
            uv = np.moveaxis(self.rig.undistort_points(np.moveaxis(uv, 1, 0)), 0, 1)
        return uv

    def projection_matrices(self, frames: np.ndarray) -> np.ndarray:
        """(B, V, 3, 4) linear image projections of frames ``frames``."""
        if self.rig is not None:
            return np.broadcast_to(self.rig.projection_matrices, (len(frames), self.num_views, 3, 4))
        return self._pick(self.projections, frames)


def _affines(image_to_heatmap: np.ndarray | None, num_views: int) -> np.ndarray:
    if image_to_heatmap is None:
        return np.broadcast_to(np.eye(2, 3), (1, num_views, 2, 3)).copy()
    A = np.asarray(image_to_heatmap, dtype=np.float64)
    if A.ndim == 3:
        A = A[None]
    if A.ndim != 4 or A.shape[1:] != (num_views, 2, 3) or not np.all(np.isfinite(A)):
        raise MvposeError(
            f"field 'image_to_heatmap' must be finite with shape (V, 2, 3) or (F, V, 2, 3) with V={num_views}, "
            f"got {A.shape}"
        )
    invert_affine(A)  # raises when singular
    return A


def usable_views(heatmaps: np.ndarray) -> np.ndarray:
    """(B, V, J, H, W) maps -> (B, V, J) float32 1/0: the map holds no NaN."""
    return np.all(np.isfinite(heatmaps), axis=(-2, -1)).astype(np.float32)


class UnarySampler:
    """The PSM unary of one batch of frames: the maps laid out for sampling and the view weights, once.

    ``estimate_psm`` samples the same maps 12 times per frame (t = 0, each refinement pass, the final
    score); building the tensors and checking the weights once is most of the cost at these sizes.
    heatmaps : (B, V, J, H, W) float32 with NaN maps already zeroed; usable : (B, V, J) 1/0
    (``usable_views``); policy : one of ``OUTSIDE_POLICIES``.
    """

    def __init__(self, heatmaps: np.ndarray | torch.Tensor, usable: np.ndarray, policy: str = "zero") -> None:
        import torch

        if policy not in OUTSIDE_POLICIES:
            raise MvposeError(f"parameter 'outside_policy' must be one of {OUTSIDE_POLICIES}, got {policy!r}")
        maps = heatmaps if isinstance(heatmaps, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(heatmaps))
        self.shape = tuple(maps.shape)  # (B, V, J, H, W)
        B, V, J, H, W = self.shape
        self._by_view = maps.reshape(B * V, J, H, W)  # points shared by a view's joints: joints are channels
        self._by_map = maps.reshape(B * V * J, 1, H, W)  # points per joint
        self.policy = policy
        self.weight = torch.from_numpy(np.ascontiguousarray(usable, dtype=np.float32))  # (B, V, J)
        self.all_usable = bool(torch.all(self.weight == 1.0))

    def mean(self, uv: np.ndarray, mode: str = "bilinear") -> np.ndarray:
        """Mean over views of each joint's heatmap at ``uv`` (see ``mean_heatmap``). Returns (B, J, M) float32.

        uv : (B, V, 1, M, 2) points shared by all joints, or (B, V, J, M, 2) per joint, heatmap pixels,
        NaN for a point behind the camera.
        """
        import torch

        B, V, J, H, W = self.shape
        M = uv.shape[-2]
        points = uv.astype(np.float32)
        if not np.isfinite(uv).all():  # behind a camera: off every grid
            points[~(np.isfinite(uv[..., 0]) & np.isfinite(uv[..., 1]))] = _FAR_OUTSIDE
        if uv.shape[2] == 1:
            flat = sample_flat(self._by_view, points.reshape(B * V, 1, M, 2), mode)
        else:
            flat = sample_flat(self._by_map, points.reshape(B * V * J, 1, M, 2), mode)
        values = flat.reshape(B, V, J, M)
        if self.policy == "zero":
            if self.all_usable:  # every view usable: a plain mean
                return values.mean(dim=1).numpy()
            total = (values * self.weight[..., None]).sum(dim=1)
            count = self.weight.sum(dim=1)[..., None]
        else:
            u, v = points[..., 0], points[..., 1]
            inside = torch.from_numpy(((u >= -0.5) & (u <= W - 0.5) & (v >= -0.5) & (v <= H - 0.5)).astype(np.float32))
            seen = inside * self.weight[..., None]  # (B, V, J, M)
            total = (values * seen).sum(dim=1)
            count = seen.sum(dim=1)
            total = torch.where(count >= _MIN_VISIBLE_VIEWS, total, torch.zeros_like(total))
        return (total / count.clamp(min=1.0)).numpy()


def mean_heatmap(
    heatmaps: np.ndarray | torch.Tensor,
    usable: np.ndarray,
    uv: np.ndarray,
    policy: str = "zero",
    mode: str = "bilinear",
) -> np.ndarray:
    """Mean over views of each joint's heatmap at projected points (the PSM unary, linear scale).

    heatmaps : (B, V, J, H, W) float32 with NaN maps already zeroed; usable : (B, V, J) 1/0
    (``usable_views``). uv : (B, V, 1, M, 2) points shared by all joints, or (B, V, J, M, 2) per joint,
    heatmap pixels, NaN for a point behind the camera. policy : one of ``OUTSIDE_POLICIES``;
    mode : one of ``heatmaps.INTERPOLATIONS``. Returns (B, J, M) float32. For repeated sampling of the
    same maps, build one ``UnarySampler``.
    """
    return UnarySampler(heatmaps, usable, policy).mean(uv, mode)

