"""The learned dense fusion on fixed image regions, so its pixel maps stay exact when person crops move.

A dense fusion matrix maps pixel q of view v to pixel p of view u; that relation is fixed only if
the pixels are. On person crops it is not: held-out crops sit a median 12.7 of 32 heatmap pixels
away from the mean training crop on H36M (``bench/results/fusion_experiments.json``), so a matrix
learned on crop grids is wrong for most frames, and cannot beat the epipolar Sum computed from each
frame's own crops. Here the matrices live on one fixed grid per camera (``G x G`` cells over the
region of the image the person moves in, ``region_affines`` image -> grid px): each crop heatmap is
resampled onto its camera's region grid, the learned (P, G^2, G^2) matrices warp it there, and the
result is resampled back onto the target crop. Own heatmaps never leave their crop grid. All steps
are linear and differentiable; ``from_geometry`` starts the matrices at the Sum operator of the region
cameras, which is then the same for every frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mvpose_ros.core.fusion.fusion_layer import CrossViewFusion, PairFusion, SparseCrossViewFusion, check_heatmaps
from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.core.heatmaps.maps import apply_affine, compose_affine, crop_affine, invert_affine
from mvpose_ros.errors import MvposeError

__all__ = ["RegionCrossViewFusion", "region_affines_from_crops"]


def region_affines_from_crops(heatmap_affines: np.ndarray, heatmap_size: int, grid: int,
                              margin: float = 1.1) -> np.ndarray:
    """(V, 2, 3) image -> region-grid affines: per view, the square around every crop (``margin`` wider).

    heatmap_affines: (N, V, 2, 3) image -> crop-heatmap affines of the groups the layer will see.
    """
    A = np.asarray(heatmap_affines, dtype=np.float64)
    if A.ndim != 4 or A.shape[-2:] != (2, 3):
        raise MvposeError(f"region fusion: heatmap affines must be (N, V, 2, 3), got {A.shape}")
    corners = np.array([[-0.5, -0.5], [heatmap_size - 0.5, -0.5], [-0.5, heatmap_size - 0.5],
                        [heatmap_size - 0.5, heatmap_size - 0.5]])
    image = apply_affine(invert_affine(A), np.broadcast_to(corners, A.shape[:2] + corners.shape))  # (N, V, 4, 2)
    lo, hi = image.min(axis=(0, 2)), image.max(axis=(0, 2))  # (V, 2)
    side = margin * (hi - lo).max(axis=-1)
    return crop_affine((lo + hi) / 2, side, (grid, grid))


def _sampling_grid(affines: np.ndarray, size: int) -> torch.Tensor:
    """For (M, 2, 3) maps from an output grid of ``size`` px to a source grid's px: grid_sample positions."""
    ys, xs = np.meshgrid(np.arange(size, dtype=np.float64), np.arange(size, dtype=np.float64), indexing="ij")
    cells = np.stack([xs.ravel(), ys.ravel()], axis=-1)
    return torch.from_numpy(apply_affine(affines, np.broadcast_to(cells, affines.shape[:-2] + cells.shape)))


class RegionCrossViewFusion(nn.Module):
    """Dense learned fusion on fixed per-camera region grids (see the module docstring).

    forward(heatmaps (B, V, J, h, h), heatmap_affines (B, V, 2, 3) image -> crop heatmap) -> fused
    (B, V, J, h, h). ``inner`` is a ``CrossViewFusion`` (dense) or ``SparseCrossViewFusion`` (the
    epipolar band only: far fewer weights, so finer region grids) of the region grids; its
    ``combination`` mixes the own crop heatmap with the warped maps brought back to the crop.
    """

    def __init__(self, inner: PairFusion, region_affines: np.ndarray, heatmap_size: int):
        super().__init__()
        self.inner = inner
        self.heatmap_size = int(heatmap_size)
        regions = np.asarray(region_affines, dtype=np.float64)
        if regions.shape != (inner.num_views, 2, 3):
            raise MvposeError(f"region fusion: need ({inner.num_views}, 2, 3) region affines, got {regions.shape}")
        self.register_buffer("region_affines", torch.from_numpy(regions))

    @classmethod
    def from_geometry(cls, cameras: Sequence[Camera], region_affines: np.ndarray, heatmap_size: int,
                      grid: int, band_px: float | None = None, **kwargs) -> RegionCrossViewFusion:
        """Matrices set to the epipolar Sum operator of the region-grid cameras (image cameras in).

        band_px: None for dense matrices, else sparse ones holding the band of that width (grid px).
        """
        regions = np.asarray(region_affines, dtype=np.float64)
        grid_cams = [cam.with_affine(A, grid, grid) for cam, A in zip(cameras, regions)]
        inner = (CrossViewFusion.from_geometry(grid_cams, "sum", **kwargs) if band_px is None else
                 SparseCrossViewFusion.from_geometry(grid_cams, band_px=band_px, **kwargs))
        return cls(inner, regions, heatmap_size)

    @property
    def grid(self) -> int:
        return self.inner.heatmap_size[0]

    def _normalized(self, positions: torch.Tensor, size: int) -> torch.Tensor:
        return (positions / max(size - 1, 1) * 2 - 1).float()

    def forward(self, heatmaps: torch.Tensor, heatmap_affines: np.ndarray | torch.Tensor) -> torch.Tensor:
        V, h, G = self.inner.num_views, self.heatmap_size, self.grid
        check_heatmaps(heatmaps, V, (h, h), "region fusion")
        B, _, J = heatmaps.shape[:3]
        crops = np.asarray(heatmap_affines, dtype=np.float64)
        if crops.shape != (B, V, 2, 3):
            raise MvposeError(f"region fusion: heatmap affines must be ({B}, {V}, 2, 3), got {crops.shape}")
        regions = self.region_affines.cpu().numpy()
        to_crop = compose_affine(crops, invert_affine(regions)[None])  # region px -> crop px
        to_region = compose_affine(regions[None], invert_affine(crops))  # crop px -> region px
        sample_in = self._normalized(_sampling_grid(to_crop, G), h).reshape(B * V, G, G, 2)
        on_region = F.grid_sample(heatmaps.reshape(B * V, J, h, h), sample_in.to(heatmaps.device), mode="bilinear",
                                  padding_mode="zeros", align_corners=True).reshape(B, V, J, G, G)
        warped = self.inner.warp(on_region)  # (B, V, V-1, J, G, G) on the targets' region grids
        sample_out = self._normalized(_sampling_grid(to_region, h), G).reshape(B, V, 1, h, h, 2)
        sample_out = sample_out.expand(B, V, V - 1, h, h, 2).reshape(B * V * (V - 1), h, h, 2)
        back = F.grid_sample(warped.reshape(B * V * (V - 1), J, G, G), sample_out.to(heatmaps.device),
                             mode="bilinear", padding_mode="zeros", align_corners=True)
        return self.inner.combination(heatmaps, back.reshape(B, V, V - 1, J, h, h))

    def config(self) -> dict:
        """``{"kind": "region", "heatmap_size", "region_affines", "inner": inner layer's config}``."""
        return {"kind": "region", "heatmap_size": self.heatmap_size, "region_affines": self.region_affines.tolist(),
                "inner": self.inner.config()}
