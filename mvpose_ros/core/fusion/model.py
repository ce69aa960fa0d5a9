"""Backbone + cross-view fusion for a multi-view batch, the heatmap loss, and building models from configs.

A model config is a plain dict ``{"backbone": BackboneConfig fields, "fusion": fusion config or None}``;
a fusion config is ``layer.config()``: ``{"kind": "dense" | "sparse" | "epipolar" | "epipolar_band", ...}``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch import nn

from mvpose_ros.core.fusion.backbone import BackboneConfig, PoseResNet
from mvpose_ros.core.fusion.fusion_layer import CrossViewFusion, PairFusion, SparseCrossViewFusion
from mvpose_ros.core.fusion.geometric import EpipolarBandFusion, EpipolarFusion
from mvpose_ros.core.fusion.region_fusion import RegionCrossViewFusion
from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.errors import MvposeError

__all__ = [
    "MultiViewPoseNet",
    "FUSION_KINDS",
    "build_fusion",
    "build_model",
    "joints_mse_loss",
    "multiview_loss",
]

#: Fusion layer classes by the ``kind`` of their config.
FUSION_KINDS: dict[str, type[PairFusion]] = {
    "dense": CrossViewFusion,
    "sparse": SparseCrossViewFusion,
    "epipolar": EpipolarFusion,
    "epipolar_band": EpipolarBandFusion,
}
_NEEDS_CAMERAS = ("epipolar", "epipolar_band")


class MultiViewPoseNet(nn.Module):
    """Images (B, V, 3, H, W) -> (heatmaps_before, heatmaps_after), each (B, V, J, H/s, W/s).

    The backbone runs on all B*V images at once (shared weights). Without a fusion layer
    ``after`` is ``before``.
    """

    def __init__(self, backbone: PoseResNet, fusion: PairFusion | None = None):
        super().__init__()
        self.backbone = backbone
        self.fusion = fusion

    def forward(self, images: torch.Tensor, heatmap_affines=None) -> tuple[torch.Tensor, torch.Tensor]:
        """heatmap_affines (B, V, 2, 3) image -> heatmap: needed by a region fusion (moving crops)."""
        if images.ndim != 5 or images.shape[2] != 3:
            raise MvposeError(f"multi-view model: images must be (B, V, 3, H, W), got {tuple(images.shape)}")
        B, V = images.shape[:2]
        heatmaps = self.backbone(images.flatten(0, 1))
        before = heatmaps.reshape(B, V, *heatmaps.shape[1:])
        if isinstance(self.fusion, RegionCrossViewFusion):
            if heatmap_affines is None:
                raise MvposeError("multi-view model: its region fusion needs each view's heatmap affine")
            return before, self.fusion(before, heatmap_affines)
        after = before if self.fusion is None else self.fusion(before)
        return before, after

    def config(self) -> dict:
        """Plain-dict config that ``build_model`` turns back into this architecture."""
        return {"backbone": self.backbone.config.to_dict(),
                "fusion": None if self.fusion is None else self.fusion.config()}


def build_fusion(config: Mapping | None, cameras: Sequence[Camera] | None = None,
                 source: str = "fusion config") -> PairFusion | RegionCrossViewFusion | None:
    """Fusion layer from its config; geometric kinds take ``cameras`` now or via ``set_cameras`` later."""
    if config is None:
        return None
    if isinstance(config, Mapping) and config.get("kind") == "region":
        try:
            inner = build_fusion(config["inner"], None, source)
            return RegionCrossViewFusion(inner, np.asarray(config["region_affines"], dtype=np.float64),
                                         int(config["heatmap_size"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise MvposeError(f"{source}: bad region fusion config ({type(exc).__name__}: {exc})") from exc
    if not isinstance(config, Mapping) or config.get("kind") not in FUSION_KINDS:
        kind = config.get("kind") if isinstance(config, Mapping) else config
        raise MvposeError(f"{source}: fusion 'kind' must be one of {list(FUSION_KINDS)}, got {kind!r}")
    kwargs = {k: v for k, v in config.items() if k != "kind"}
    if config["kind"] in _NEEDS_CAMERAS and cameras is not None:
        kwargs["cameras"] = cameras
    try:
        return FUSION_KINDS[config["kind"]](**kwargs)
    except TypeError as exc:
        raise MvposeError(f"{source}: bad fusion fields for kind '{config['kind']}' ({exc})") from exc


def build_model(config: Mapping, cameras: Sequence[Camera] | None = None,
                source: str = "model config") -> MultiViewPoseNet:
    """``MultiViewPoseNet`` from ``{"backbone": {...}, "fusion": {...} | None}``."""
    if not isinstance(config, Mapping) or not isinstance(config.get("backbone"), Mapping):
        raise MvposeError(f"{source}: model config needs a 'backbone' mapping")
    try:  # a config from a damaged or hostile checkpoint may hold any value in any field
        backbone = PoseResNet(BackboneConfig.from_dict(dict(config["backbone"]), source))
        return MultiViewPoseNet(backbone, build_fusion(config.get("fusion"), cameras, source))
    except MvposeError:
        raise
    except (TypeError, ValueError, OverflowError, IndexError, KeyError, RuntimeError) as exc:
        raise MvposeError(f"{source}: bad model config ({type(exc).__name__}: {exc})") from exc


def joints_mse_loss(pred: torch.Tensor, target: torch.Tensor, target_weight: torch.Tensor) -> torch.Tensor:
    """Mean of (w * (pred - target))^2 over all elements; pred, target (..., J, h, w), weight (..., J).

    Joints with weight 0 (unlabelled) add nothing, even where their target is NaN. This is the
    official JointsMSELoss divided by J (it sums per-joint means); per view it is a plain mean.
    """
    if pred.shape != target.shape or tuple(target_weight.shape) != tuple(pred.shape[:-2]):
        raise MvposeError(
            f"heatmap loss: pred {tuple(pred.shape)} and target {tuple(target.shape)} must match and the "
            f"weights must be {tuple(pred.shape[:-2])}, got {tuple(target_weight.shape)}"
        )
    weight = target_weight.to(pred.dtype)[..., None, None]
    target = torch.where(weight > 0, target.to(pred.dtype), 0.0)
    return ((pred - target) * weight).square().mean()


def multiview_loss(before: torch.Tensor, after: torch.Tensor, target: torch.Tensor,
                   target_weight: torch.Tensor) -> torch.Tensor:
    """Loss on every view before and after fusion: heatmaps (B, V, J, h, w), weights (B, V, J)."""
    return joints_mse_loss(before, target, target_weight) + joints_mse_loss(after, target, target_weight)
