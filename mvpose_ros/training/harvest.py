"""Pseudo labels for a new rig without annotation (Qiu et al. 2019, sec. 3.3): detect, triangulate, keep agreement.

A single-view 2D model (a checkpoint's backbone, or any heatmap function) runs on every view's person
crop; the peaks, mapped back to image pixels, are triangulated robustly (``triangulate_robust``: view
pairs as hypotheses, inliers within ``threshold_px``). A joint's label in a view is the reprojection of
its 3D point, with weight 1 where that view's own detection agrees within ``threshold_px`` and the
point rests on at least ``min_views`` agreeing views, else weight 0 (not trained on); detections with a
heatmap peak below ``min_peak`` take no part (a weak peak is often a guess; on the small committed model
``min_views=3, min_peak=0.4`` rejects about 40% of the joint-views and 96% of the rest are right). Training the
fusion network on these labels (``mvpose train`` with ``data.source: bag`` and ``data.labels``)
adapts it to the rig.

Label file (``.npz``, plain arrays, read without pickle): ``stamps_ns`` (F,) int64 frame stamps of the
bag, ``keypoints_2d`` (F, V, J, 2) image px (NaN: no 3D point), ``weights`` (F, V, J) 0/1,
``detections_2d`` (F, V, J, 2) raw peaks, ``joints_3d`` (F, J, 3) metres, ``threshold_px`` ().

Crops: the person box per view comes from ``boxes='keypoints'`` (the bag's 2D topics, used only to
place the crop, a stand-in for a person detector) or ``'full'`` (a first pass on the whole image,
square-padded; the triangulated, reprojected joints that agree across views place a tighter crop, twice,
before the labelling pass).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from mvpose_ros.core.fusion.inputs import CropSpec, normalize_images, person_boxes
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.geometry.triangulation import triangulate_robust
from mvpose_ros.core.heatmaps.maps import apply_affine, argmax_subpixel, invert_affine
from mvpose_ros.core.safe_load import load_npz
from mvpose_ros.errors import MvposeError

__all__ = ["HeatmapFn", "HarvestResult", "CropBatch", "backbone_heatmaps", "harvest_frames", "harvest_bag",
           "harvest_with_checkpoint", "save_labels", "load_labels", "LABEL_FIELDS"]

#: images (N, 3, S, S) normalized float -> heatmaps (N, J, h, w).
HeatmapFn = Callable[[torch.Tensor], torch.Tensor]
LABEL_FIELDS = ("stamps_ns", "keypoints_2d", "weights", "detections_2d", "joints_3d", "threshold_px")
_BOXES = ("keypoints", "full")
_MIN_BOX_JOINTS = 4  # agreeing joints a whole-image pass needs to place the next crop
_BOX_THRESHOLDS = (4.0, 2.0)  # agreement thresholds (x threshold_px) of the box-finding passes


def backbone_heatmaps(model: torch.nn.Module, batch: int = 16) -> HeatmapFn:
    """A HeatmapFn from a ``MultiViewPoseNet`` (its backbone only: no fusion) in eval mode."""
    model.eval()

    def run(images: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return torch.cat([model.backbone(images[k:k + batch]) for k in range(0, len(images), batch)])

    return run


@dataclass
class HarvestResult:
    """Label arrays (see the module docstring) and the share of labelled joint-views rejected."""

    stamps_ns: np.ndarray
    keypoints_2d: np.ndarray
    weights: np.ndarray
    detections_2d: np.ndarray
    joints_3d: np.ndarray
    threshold_px: float
    crops: CropBatch | None = None

    @property
    def rejected_share(self) -> float:
        """Fraction of (frame, view, joint) entries with weight 0."""
        return float(1.0 - self.weights.mean()) if self.weights.size else float("nan")


def _detect(images: list[np.ndarray], centers: np.ndarray, sides: np.ndarray, spec: CropSpec,
            heatmap_fn: HeatmapFn) -> tuple[np.ndarray, np.ndarray, CropBatch]:
    """(peaks (V, J, 2) in image px, peak values (V, J), the crops and their heatmaps) of each view's box."""
    crops, heat = spec.affines(centers, sides)
    S = spec.input_size
    batch = np.stack([cv2.warpAffine(img, A, (S, S), flags=cv2.INTER_LINEAR) for img, A in zip(images, crops)])
    maps = heatmap_fn(normalize_images(batch)).detach().float().numpy()
    if maps.shape[-2:] != (spec.heatmap_size, spec.heatmap_size):
        raise MvposeError(f"harvest: the model gives {maps.shape[-2:]} heatmaps, the crop spec expects "
                          f"{spec.heatmap_size} px (set --input-size to the model's input)")
    uv, peak = argmax_subpixel(maps)
    return apply_affine(invert_affine(heat), uv), peak, CropBatch(batch, crops, heat, maps)


@dataclass
class CropBatch:
    """The labelled crops of harvested frames: images (F, V, S, S, 3) uint8, crop and heatmap affines
    (F, V, 2, 3) from image px, and the model's heatmaps of them (F, V, J, h, w) float32.
    """

    images: np.ndarray
    crop_affines: np.ndarray
    heatmap_affines: np.ndarray
    heatmaps: np.ndarray


def _whole_image_boxes(images: list[np.ndarray], rig: CameraRig, spec: CropSpec, heatmap_fn: HeatmapFn,
                       threshold_px: float, min_views: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Person boxes (centres (V, 2), sides (V,)) from the images alone, or None where no person agrees.

    A pass on the whole (square-padded) image, then passes on the boxes of the joints that agree
    across views, each with a tighter agreement test (``_BOX_THRESHOLDS`` x threshold_px).
    """
    sizes = np.array([[img.shape[1], img.shape[0]] for img in images], dtype=np.float64)
    centers, sides = sizes / 2 - 0.5, sizes.max(axis=1)
    for factor in _BOX_THRESHOLDS:
        first, _, _ = _detect(images, centers, sides, spec, heatmap_fn)
        points, inliers = triangulate_robust(first, rig, threshold_px=factor * threshold_px, min_views=min_views)
        supported = inliers.sum(axis=0) >= min_views  # (J,): a wrong point would blow the box up
        reproj = np.where(supported[None, :, None], rig.project(points), np.nan)
        if supported.sum() < _MIN_BOX_JOINTS or not np.isfinite(reproj).all(-1).any(-1).all():
            return None
        centers, sides = person_boxes(reproj, spec.margin, spec.min_box_px)
    return centers, sides


def harvest_frames(frames: Iterable, rig: CameraRig, heatmap_fn: HeatmapFn, spec: CropSpec | None = None,
                   threshold_px: float = 20.0, min_views: int = 2, boxes: str = "keypoints",
                   min_peak: float = 0.0, keep_crops: bool = False) -> HarvestResult:
    """Pseudo labels for ``frames`` (objects with ``stamp_ns``, ``images`` (V of (H, W, 3)), ``keypoints_2d``).

    min_peak: detections whose heatmap maximum is below it take no part (weight 0 in triangulation).
    keep_crops: also return the crops and the model's heatmaps of them (``HarvestResult.crops``), so a
    caller can train on them without reading the frames again.

    Raises MvposeError for a bad ``boxes`` or threshold, or frames without 2D keypoints when boxes
    come from them.
    """
    if boxes not in _BOXES:
        raise MvposeError(f"harvest: 'boxes' must be one of {_BOXES}, got {boxes!r}")
    if not np.isfinite(threshold_px) or threshold_px <= 0:
        raise MvposeError(f"harvest: 'threshold_px' must be positive, got {threshold_px!r}")
    spec = spec or CropSpec()
    stamps, detections, peaks, kept = [], [], [], []
    for frame in frames:
        if boxes == "keypoints":
            if frame.keypoints_2d is None:
                raise MvposeError("harvest: boxes='keypoints' needs the bag's 2D topics; use boxes='full'")
            centers, sides = person_boxes(frame.keypoints_2d, spec.margin, spec.min_box_px)
        else:
            boxes_found = _whole_image_boxes(list(frame.images), rig, spec, heatmap_fn, threshold_px, min_views)
            if boxes_found is None:
                continue  # the whole-image pass found no consistent person
            centers, sides = boxes_found
        stamps.append(int(frame.stamp_ns))
        uv, peak, batch = _detect(list(frame.images), centers, sides, spec, heatmap_fn)
        detections.append(uv)
        peaks.append(peak)
        if keep_crops:
            kept.append(batch)
    if not detections:
        raise MvposeError("harvest: no frame to label")
    det = np.stack(detections)  # (F, V, J, 2)
    confident = (np.stack(peaks) >= min_peak).astype(np.float64)  # (F, V, J)
    points, inliers = triangulate_robust(det, rig, confident, threshold_px=threshold_px, min_views=min_views)
    reproj = np.moveaxis(rig.project(points), 0, 1)  # (F, V, J, 2)
    supported = inliers.sum(axis=-2) >= min_views  # (F, J)
    error = np.linalg.norm(reproj - det, axis=-1)
    with np.errstate(invalid="ignore"):
        keep = inliers & supported[:, None, :] & (error < threshold_px) & (confident > 0)
    crops = CropBatch(*(np.stack([getattr(b, k) for b in kept]) for k in
                        ("images", "crop_affines", "heatmap_affines", "heatmaps"))) if keep_crops else None
    return HarvestResult(np.array(stamps, dtype=np.int64), reproj, keep.astype(np.float32), det, points,
                         float(threshold_px), crops)


def harvest_bag(path: str | Path, heatmap_fn: HeatmapFn, spec: CropSpec | None = None, threshold_px: float = 20.0,
                min_views: int = 2, boxes: str = "keypoints", max_frames: int | None = None,
                min_peak: float = 0.0, frame_stride: int = 1, keep_crops: bool = False) -> HarvestResult:
    """``harvest_frames`` over a bag in the mvpose layout (``BagReader``): every ``frame_stride``-th frame,
    at most ``max_frames`` of them.
    """
    from itertools import islice

    from mvpose_ros.io.bag_reader import BagReader

    if frame_stride < 1:
        raise MvposeError(f"harvest: 'frame_stride' must be >= 1, got {frame_stride}")
    stop = None if max_frames is None else max_frames * frame_stride
    with BagReader(path) as reader:
        return harvest_frames(islice(reader.frames(), 0, stop, frame_stride), reader.rig, heatmap_fn, spec,
                              threshold_px, min_views, boxes, min_peak, keep_crops)


def harvest_with_checkpoint(path: str | Path, checkpoint: str | Path, out: str | Path, input_size: int = 128,
                            threshold_px: float = 20.0, min_views: int = 2, boxes: str = "keypoints",
                            max_frames: int | None = None, min_peak: float = 0.0) -> HarvestResult:
    """``mvpose harvest``: a project checkpoint's backbone on ``input_size`` px crops of the bag; labels saved."""
    from mvpose_ros.core.fusion.checkpoints import load_checkpoint

    model = load_checkpoint(checkpoint)
    spec = CropSpec(input_size, input_size // model.backbone.config.stride)
    result = harvest_bag(path, backbone_heatmaps(model), spec, threshold_px, min_views, boxes, max_frames, min_peak)
    save_labels(out, result)
    return result


def save_labels(path: str | Path, result: HarvestResult) -> Path:
    """Write the label ``.npz`` (fields ``LABEL_FIELDS``)."""
    path = Path(path)
    if not path.parent.is_dir():
        raise MvposeError(f"labels '{path}': folder '{path.parent}' does not exist")
    np.savez_compressed(path, **{name: np.asarray(getattr(result, name)) for name in LABEL_FIELDS})
    return path


def load_labels(path: str | Path) -> dict[str, np.ndarray]:
    """Read a label ``.npz``; MvposeError naming the file and field when one is missing or malformed."""
    path = Path(path)
    if not path.is_file():
        raise MvposeError(f"labels '{path}' not found")
    arrays = load_npz(path, "labels")
    table = {name: arrays[name] for name in LABEL_FIELDS if name in arrays}
    missing = [name for name in LABEL_FIELDS if name not in table]
    if missing:
        raise MvposeError(f"labels '{path}': missing fields {missing}")
    f = len(table["stamps_ns"])
    kp, w = table["keypoints_2d"], table["weights"]
    if kp.ndim != 4 or kp.shape[0] != f or kp.shape[-1] != 2 or w.shape != kp.shape[:-1]:
        raise MvposeError(f"labels '{path}': field 'keypoints_2d' must be (F, V, J, 2) and 'weights' (F, V, J) "
                          f"with F = {f}, got {kp.shape} and {w.shape}")
    return table
