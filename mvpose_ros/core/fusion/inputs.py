"""What the fusion network takes in: square person crops (geometry and boxes) and ImageNet-normalized images.

A crop is a square box around the person (``margin`` times the extent of its 2D joints, at least
``min_box_px``) resized to the network's ``input_size``; the image -> crop and image -> heatmap affines are
kept so predictions map back to image pixels and each view's heatmap-grid camera is known.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mvpose_ros.core.heatmaps.maps import crop_affine, heatmap_affine
from mvpose_ros.errors import MvposeError

__all__ = ["CropSpec", "IMAGENET_MEAN", "IMAGENET_STD", "person_boxes", "normalize_images"]

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


@dataclass(frozen=True)
class CropSpec:
    """Crop geometry: square network input (px), square heatmap (px), target sigma (heatmap px), box margin."""

    input_size: int = 128
    heatmap_size: int = 32
    sigma: float = 1.0
    margin: float = 1.25
    min_box_px: float = 32.0

    def __post_init__(self) -> None:
        if self.input_size < 8 or self.heatmap_size < 2 or self.input_size % self.heatmap_size:
            raise MvposeError(f"crop: 'input_size' ({self.input_size}) must be a multiple of 'heatmap_size' "
                              f"({self.heatmap_size}), both positive")
        if not self.sigma > 0 or not self.margin > 0 or not self.min_box_px > 0:
            raise MvposeError("crop: 'sigma', 'margin' and 'min_box_px' must be positive")

    def affines(self, centers: np.ndarray, sides: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(image -> crop (..., 2, 3), image -> heatmap (..., 2, 3)) for boxes centres (..., 2), sides (...)."""
        crop = crop_affine(centers, sides, (self.input_size, self.input_size))
        size = (self.input_size, self.input_size)
        return crop, heatmap_affine(size, (self.heatmap_size, self.heatmap_size), crop)


def person_boxes(keypoints_2d: np.ndarray, margin: float = 1.25, min_side: float = 32.0) -> tuple:
    """Square boxes around 2D joints: (centres (..., 2), sides (...)), NaN joints ignored.

    keypoints_2d: (..., J, 2) pixels. Side = margin * the larger extent, at least ``min_side``.
    Raises MvposeError where a box has no finite joint.
    """
    uv = np.asarray(keypoints_2d, dtype=np.float64)
    finite = np.isfinite(uv).all(axis=-1)
    if not finite.any(axis=-1).all():
        raise MvposeError("person box: a view has no finite 2D joint to place its crop")
    lo = np.where(finite[..., None], uv, np.inf).min(axis=-2)
    hi = np.where(finite[..., None], uv, -np.inf).max(axis=-2)
    return (lo + hi) / 2, np.maximum(margin * (hi - lo).max(axis=-1), min_side)


def normalize_images(images: np.ndarray) -> torch.Tensor:
    """uint8 (..., H, W, 3) RGB -> float32 (..., 3, H, W), ImageNet-normalized."""
    x = (np.asarray(images, dtype=np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return torch.from_numpy(np.ascontiguousarray(np.moveaxis(x, -1, -3)))
