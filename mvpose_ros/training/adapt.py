"""Label-free adaptation of the fusion layer to a new rig (Qiu et al. 2019, sec. 3.3): ``mvpose adapt``.

1. Pseudo labels: the checkpoint's backbone on every ``frame_stride``-th frame of the recording,
   robustly triangulated; a joint-view keeps the reprojection of its 3D point where the views agree
   (``training.harvest``). Person crops come from the bag's 2D topics (``boxes='keypoints'``, the
   default: only where the crop goes, a stand-in for a person detector) or from whole-image passes
   (``'full'``: images and calibration only). With the small shipped model 'full' is not usable yet: on
   a rendered Pose2Sim-rig recording its crops come out about twice the person's box and the labels it
   keeps have a median error of 114 px (31 px with 'keypoints'; ``bench/results/fusion_experiments.json``,
   runs ``adapt_pose2sim_full_region`` and ``adapt_pose2sim_kpboxes``); crops from a person
   detector are the missing piece.
2. The crops the labels were detected on and the backbone's heatmaps of them, kept from step 1 (the
   recording is read once).
3. The learned fusion layer for this rig, started from the epipolar Sum operator, fitted to the pseudo
   labels on the fixed heatmaps (``training.fusion_fit``): by default on fixed region grids with the
   epipolar band only (``RegionCrossViewFusion``, exact for every crop), or (``layer='dense'``) the
   paper's dense layer on the mean crop's grid.
4. Checkpoint: the same backbone with the new fusion layer; the labels beside it (``*.labels.npz``).

Cost on a CPU: decoding every frame of the bag once (the reader decodes skipped frames too), the
backbone on V crops per labelled frame (2 V with ``boxes='full'``), plus ``steps`` fusion steps
(independent of the recording's length).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mvpose_ros.core.fusion.checkpoints import load_checkpoint, save_checkpoint
from mvpose_ros.core.fusion.fusion_layer import CrossViewFusion
from mvpose_ros.core.fusion.inputs import CropSpec
from mvpose_ros.core.fusion.region_fusion import RegionCrossViewFusion, region_affines_from_crops
from mvpose_ros.errors import MvposeError
from mvpose_ros.training.dataset import MultiViewDataset
from mvpose_ros.training.fusion_fit import dataset_targets, fit_fusion
from mvpose_ros.training.harvest import HarvestResult, backbone_heatmaps, harvest_bag, save_labels
from mvpose_ros.training.train import reference_cameras

__all__ = ["SHIPPED_CHECKPOINT", "AdaptResult", "adapt_rig", "labels_path"]

SHIPPED_CHECKPOINT = Path(__file__).resolve().parents[1] / "data" / "models" / "fusion_small_h36m.pt"


@dataclass
class AdaptResult:
    """What ``adapt_rig`` did: output files, frames labelled and trained on, rejected share, seconds per phase."""

    out: Path
    labels: Path
    frames_labelled: int
    frames_trained: int
    rejected_share: float
    steps: int
    harvest_s: float
    maps_s: float
    fit_s: float
    final_loss: float

    @property
    def seconds(self) -> float:
        return self.harvest_s + self.maps_s + self.fit_s


def labels_path(out: str | Path) -> Path:
    """Where ``adapt_rig`` writes the pseudo labels of a model written to ``out``."""
    out = Path(out)
    return out.with_name(out.stem + ".labels.npz")


def _bag_rig(bag: str | Path):
    from mvpose_ros.io.bag_reader import BagReader

    with BagReader(bag) as reader:
        return reader.rig


def labelled_crops(harvest: HarvestResult, rig, spec: CropSpec) -> tuple[MultiViewDataset, torch.Tensor]:
    """The harvested crops as a training set (pseudo labels, their weights) and the backbone's heatmaps of them.

    The crops are those the labels were detected on (no second pass over the recording).
    """
    c = harvest.crops
    if c is None:
        raise MvposeError("adapt: the harvest kept no crops (keep_crops=False)")
    kept = harvest.weights > 0
    keypoints = np.where(kept[..., None], harvest.keypoints_2d, np.nan)
    data = MultiViewDataset(c.images, c.crop_affines, c.heatmap_affines, keypoints, harvest.weights, kept, rig, spec)
    return data, torch.from_numpy(c.heatmaps)


def _fusion_layer(kind: str, data: MultiViewDataset, grid: int, band_px: float):
    """(layer started at the Sum operator, per-group affines it needs or None) for the recording's rig."""
    if kind == "dense":
        return CrossViewFusion.from_geometry(reference_cameras(data), "sum", combination="learned"), None
    if kind != "region":
        raise MvposeError(f"adapt: 'layer' must be 'region' or 'dense', got {kind!r}")
    regions = region_affines_from_crops(data.heatmap_affines, data.spec.heatmap_size, grid)
    layer = RegionCrossViewFusion.from_geometry(list(data.rigs[0]), regions, data.spec.heatmap_size, grid, band_px,
                                                combination="learned")
    return layer, data.heatmap_affines


def adapt_rig(bag: str | Path, out: str | Path, checkpoint: str | Path | None = None, input_size: int = 128,
              threshold_px: float = 20.0, min_views: int = 2, min_peak: float = 0.0, boxes: str = "keypoints",
              frame_stride: int = 5, max_frames: int | None = None, steps: int = 600, lr: float = 1e-4,
              batch: int = 4, seed: int = 0, threads: int | None = None, layer: str = "region", grid: int = 48,
              band_px: float = 2.0, loss: str = "softmax") -> AdaptResult:
    """Pseudo-label ``bag``, fit a dense fusion layer for its rig, write the adapted checkpoint to ``out``."""
    out = Path(out)
    if not out.parent.is_dir():
        raise MvposeError(f"adapt: output folder '{out.parent}' does not exist")
    if frame_stride < 1:
        raise MvposeError(f"adapt: 'frame_stride' must be >= 1, got {frame_stride}")
    if threads:
        torch.set_num_threads(int(threads))
    torch.manual_seed(seed)
    model = load_checkpoint(checkpoint or SHIPPED_CHECKPOINT)
    spec = CropSpec(input_size, input_size // model.backbone.config.stride)
    tick = time.perf_counter()
    harvest = harvest_bag(bag, backbone_heatmaps(model), spec, threshold_px, min_views, boxes, max_frames, min_peak,
                          frame_stride=frame_stride, keep_crops=True)
    labels = save_labels(labels_path(out), harvest)
    harvest_s = time.perf_counter() - tick
    tick = time.perf_counter()
    data, maps = labelled_crops(harvest, _bag_rig(bag), spec)
    targets, weights = dataset_targets(data)
    maps_s = time.perf_counter() - tick
    if not (weights > 0).any():
        raise MvposeError(f"adapt: bag '{bag}': no joint passed the multi-view agreement test "
                          f"(threshold {threshold_px} px, {min_views} views); raise --threshold-px")
    fusion, affines = _fusion_layer(layer, data, grid, band_px)
    fit = fit_fusion(fusion, maps, targets, weights, steps, lr, batch, loss, seed=seed, affines=affines)
    model.fusion = fusion
    save_checkpoint(out, model, {"adapted_from": str(Path(checkpoint or SHIPPED_CHECKPOINT).name),
                                 "bag": str(bag), "labels": labels.name, "frames": len(data), "steps": steps,
                                 "lr": lr, "loss": loss, "layer": layer, "threshold_px": threshold_px,
                                 "min_views": min_views})
    return AdaptResult(out, labels, len(harvest.stamps_ns), len(data), harvest.rejected_share, steps, harvest_s,
                       maps_s, fit.seconds, fit.losses[-1])
