"""Fitting a learned fusion layer on a frozen backbone's heatmaps, computed once (minutes on a CPU).

With the backbone frozen its heatmaps do not change between steps, so they are computed once per
group and the fusion layer alone is trained on them: thousands of steps cost what tens of full
forward passes would. Used by the fusion experiments (``bench/fusion_experiments.py``) and by
``mvpose adapt`` (pseudo labels of a new rig).

Losses on the fused maps: ``mse`` (the paper's L2 on heatmaps) or ``softmax`` (cross-entropy of a
spatial softmax of each fused map against the normalized target Gaussian: it scores where the peak
is, not the map's scale, which is what the 2D detection rate measures). ``loss_before`` does not
apply here (the backbone is frozen).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from mvpose_ros.core.fusion.fusion_layer import PairFusion
from mvpose_ros.core.fusion.model import joints_mse_loss
from mvpose_ros.core.heatmaps.maps import render_gaussians
from mvpose_ros.errors import MvposeError
from mvpose_ros.training.dataset import MultiViewDataset

__all__ = ["LOSSES", "FitResult", "backbone_maps", "dataset_targets", "softmax_heatmap_loss", "fit_fusion"]

LOSSES = ("mse", "softmax")


def backbone_maps(backbone: torch.nn.Module, dataset: MultiViewDataset, batch: int = 8) -> torch.Tensor:
    """(N, V, J, h, w) heatmaps of every group's crops through ``backbone`` in eval mode."""
    backbone.eval()
    out = []
    with torch.no_grad():
        for start in range(0, len(dataset), batch):
            images = torch.stack([dataset[i]["images"] for i in range(start, min(start + batch, len(dataset)))])
            maps = backbone(images.flatten(0, 1))
            out.append(maps.reshape(*images.shape[:2], *maps.shape[1:]))
    return torch.cat(out)


def dataset_targets(dataset: MultiViewDataset) -> tuple[torch.Tensor, torch.Tensor]:
    """(targets (N, V, J, h, w) Gaussians, weights (N, V, J)) of every group, as ``__getitem__`` makes them."""
    s = dataset.spec.heatmap_size
    uv = dataset.heatmap_keypoints(np.arange(len(dataset)))
    inside = np.isfinite(uv).all(-1) & (uv >= -0.5).all(-1) & (uv <= s - 0.5).all(-1)
    weight = np.where(inside, np.nan_to_num(dataset.weights), 0.0).astype(np.float32)
    return torch.from_numpy(render_gaussians(uv, s, s, dataset.spec.sigma)), torch.from_numpy(weight)


def softmax_heatmap_loss(pred: torch.Tensor, target: torch.Tensor, weight: torch.Tensor,
                         temperature: float = 0.05) -> torch.Tensor:
    """Weighted mean cross-entropy between softmax(pred / temperature) over pixels and the normalized target."""
    if pred.shape != target.shape or tuple(weight.shape) != tuple(pred.shape[:-2]):
        raise MvposeError(f"softmax heatmap loss: pred {tuple(pred.shape)}, target {tuple(target.shape)} and "
                          f"weights {tuple(weight.shape)} do not match")
    logp = torch.log_softmax(pred.flatten(-2) / temperature, dim=-1)
    mass = target.flatten(-2).clamp(min=0)
    mass = mass / mass.sum(-1, keepdim=True).clamp(min=1e-12)
    ce = -(mass * logp).sum(-1)
    w = weight.to(pred.dtype)
    return (ce * w).sum() / w.sum().clamp(min=1e-12)


@dataclass
class FitResult:
    """Steps run, wall seconds and the loss every ``log_every`` steps."""

    steps: int
    seconds: float
    losses: list[float] = field(default_factory=list)


def fit_fusion(layer: PairFusion | torch.nn.Module, maps: torch.Tensor, targets: torch.Tensor, weights: torch.Tensor,
               steps: int, lr: float, batch: int = 8, loss: str = "mse", seed: int = 0,
               log_every: int = 50, groups: Sequence[int] | None = None, temperature: float = 0.05,
               affines: np.ndarray | None = None, device: str | torch.device = "cpu") -> FitResult:
    """Adam on ``layer``'s parameters against targets, from fixed heatmaps ``maps`` (N, V, J, h, w).

    affines: (N, V, 2, 3) image -> crop-heatmap affines, passed to layers that need each group's crops
    (``RegionCrossViewFusion``). device: where the layer and each batch go (e.g. 'cuda'); the fixed
    heatmaps stay in host memory. The layer is moved back to the CPU at the end.
    """
    if loss not in LOSSES:
        raise MvposeError(f"fusion fit: 'loss' must be one of {LOSSES}, got '{loss}'")
    if steps < 1 or batch < 1 or not lr > 0:
        raise MvposeError(f"fusion fit: need steps >= 1, batch >= 1, lr > 0 (got {steps}, {batch}, {lr})")
    params = [p for p in layer.parameters() if p.requires_grad]
    if not params:
        raise MvposeError("fusion fit: the layer has no trainable parameters")
    pool = torch.as_tensor(list(range(len(maps))) if groups is None else list(groups))
    generator = torch.Generator().manual_seed(seed)
    layer.to(device)
    optimizer = torch.optim.Adam(params, lr=lr)
    layer.train()
    result, tick = FitResult(0, 0.0), time.perf_counter()
    for step in range(steps):
        pick = pool[torch.randint(len(pool), (batch,), generator=generator)]
        x, t, w = (a[pick].to(device) for a in (maps, targets, weights))
        fused = layer(x) if affines is None else layer(x, affines[pick.numpy()])
        if loss == "mse":
            value = joints_mse_loss(fused, t, w)
        else:
            value = softmax_heatmap_loss(fused, t, w, temperature)
        optimizer.zero_grad(set_to_none=True)
        value.backward()
        optimizer.step()
        if step % log_every == 0 or step == steps - 1:
            result.losses.append(float(value.detach()))
    layer.eval().to("cpu")
    result.steps, result.seconds = steps, time.perf_counter() - tick
    return result
