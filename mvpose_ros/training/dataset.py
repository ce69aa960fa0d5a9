"""Multi-view training groups for the fusion network: person crops, heatmap-grid cameras, 2D targets.

A group is one capture seen by V cameras. Every view is cropped around the person (a square box
``margin`` times the extent of its 2D joints, or a fixed side) and resized to ``input_size``; the
crop affine (image -> crop) and the image -> heatmap affine are kept, so the heatmap-grid camera of
each view is ``camera.with_affine(heatmap_affine, h, w)`` (what the geometric fusions need) and
predictions map back to image pixels. Targets are Gaussians (``sigma`` heatmap px) at the 2D joints
on the heatmap grid; a joint's weight is 1 where it has a label inside the crop, else 0
(``label_weights`` can lower it further, e.g. pseudo labels rejected by ``harvest``).

Sources: a ``SyntheticScene`` (rendered straight into each crop camera, no full-size image) or a bag
in the mvpose layout (``BagReader``), labelled by its 2D ground-truth topics or by a pseudo-label
``.npz`` (``harvest.load_labels``). The crop box comes from the labels' 2D joints (or from
``boxes``: the person box per frame and view). Images are normalized with the ImageNet mean/std.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from mvpose_ros.core.fusion.inputs import CropSpec, normalize_images, person_boxes
from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.heatmaps.maps import apply_affine, render_gaussians
from mvpose_ros.errors import MvposeError

__all__ = ["MultiViewDataset"]


class MultiViewDataset(Dataset):
    """N groups of V person crops with 2D labels; items are dicts of tensors (see ``__getitem__``).

    images (N, V, S, S, 3) uint8 crops; crop_affines / heatmap_affines (N, V, 2, 3) from image pixels;
    keypoints_2d (N, V, J, 2) image pixels (NaN: no label); weights (N, V, J) label weights in [0, 1];
    visibility (N, V, J) bool (for evaluation: True where the joint is not occluded); rigs: one rig for
    all groups or one per group. ``augment`` adds photometric jitter only (the geometry must stay exact
    for the fusion), seeded by ``seed`` and the item index.
    """

    def __init__(self, images: np.ndarray, crop_affines: np.ndarray, heatmap_affines: np.ndarray,
                 keypoints_2d: np.ndarray, weights: np.ndarray, visibility: np.ndarray,
                 rigs: CameraRig | Sequence[CameraRig], spec: CropSpec, augment: bool = False, seed: int = 0):
        n, v = images.shape[:2]
        for name, arr in (("crop_affines", crop_affines), ("heatmap_affines", heatmap_affines),
                          ("keypoints_2d", keypoints_2d), ("weights", weights), ("visibility", visibility)):
            if arr.shape[:2] != (n, v):
                raise MvposeError(f"multi-view dataset: '{name}' must start with ({n}, {v}), got {arr.shape}")
        self.images, self.crop_affines, self.heatmap_affines = images, crop_affines, heatmap_affines
        self.keypoints_2d, self.weights, self.visibility = keypoints_2d, weights, visibility
        self.rigs = [rigs] * n if isinstance(rigs, CameraRig) else list(rigs)
        if len(self.rigs) != n or any(len(r) != v for r in self.rigs):
            raise MvposeError(f"multi-view dataset: need one {v}-camera rig (or one per group) for {n} groups")
        self.spec, self.augment, self.seed = spec, augment, seed

    @property
    def num_views(self) -> int:
        return int(self.images.shape[1])

    @property
    def num_joints(self) -> int:
        return int(self.keypoints_2d.shape[2])

    def __len__(self) -> int:
        return int(self.images.shape[0])

    def heatmap_keypoints(self, index: int | np.ndarray) -> np.ndarray:
        """(..., V, J, 2) labels on the heatmap grid."""
        return apply_affine(self.heatmap_affines[index], self.keypoints_2d[index])

    def heatmap_cameras(self, index: int) -> list[Camera]:
        """The V cameras of group ``index``'s heatmap grids (for geometric fusion)."""
        s = self.spec.heatmap_size
        return [cam.with_affine(A, s, s) for cam, A in zip(self.rigs[index], self.heatmap_affines[index])]

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        """{'images' (V, 3, S, S), 'target' (V, J, h, h), 'target_weight' (V, J), 'index' ()}."""
        s = self.spec.heatmap_size
        uv = self.heatmap_keypoints(index)
        inside = np.isfinite(uv).all(-1) & (uv >= -0.5).all(-1) & (uv <= s - 0.5).all(-1)
        weight = np.where(inside, np.nan_to_num(self.weights[index]), 0.0).astype(np.float32)
        target = render_gaussians(uv, s, s, self.spec.sigma)
        images = self.images[index]
        if self.augment:
            rng = np.random.default_rng((self.seed, int(index)))
            gain = rng.uniform(0.7, 1.3, size=(images.shape[0], 1, 1, 3))
            bias = rng.uniform(-25, 25, size=(images.shape[0], 1, 1, 1))
            images = np.clip(images * gain + bias, 0, 255).astype(np.uint8)
        return {"images": normalize_images(images), "target": torch.from_numpy(target),
                "target_weight": torch.from_numpy(weight), "index": torch.tensor(index)}

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_scene(cls, scene, indices: Sequence[int], spec: CropSpec | None = None,
                   occluded_weight: float = 1.0, min_joints: int = 12, **kwargs) -> MultiViewDataset:
        """Render ``scene`` (``SyntheticScene``) motion frames ``indices`` straight into person crops.

        Frames where a view sees fewer than ``min_joints`` joints inside its image are skipped.
        Boxes come from the true 2D joints. occluded_weight: label weight of joints an occluder hides
        (1: they are still labelled, as in Human3.6M where the 2D truth is projected motion capture).
        """
        from mvpose_ros.io.render import render_view

        spec = spec or CropSpec()
        joints, uv, visible = scene.ground_truth(np.asarray(indices, dtype=np.intp))  # (F,J,3) (F,V,J,2) (F,V,J)
        in_image = np.stack([cam.in_image(uv[:, v]) for v, cam in enumerate(scene.rig)], axis=1)
        keep = (in_image.sum(axis=-1) >= min_joints).all(axis=-1)  # every view sees enough of the body
        if not keep.any():
            raise MvposeError(f"synthetic scene '{scene.motion.name}': no frame shows {min_joints} joints "
                              f"in every view")
        indices, joints, uv, visible, in_image = (np.asarray(indices)[keep], joints[keep], uv[keep], visible[keep],
                                                  in_image[keep])
        labelled = np.where(in_image[..., None], uv, np.nan)
        centers, sides = person_boxes(labelled, spec.margin, spec.min_box_px)
        crops, heat = spec.affines(centers, sides)
        S = spec.input_size
        images = np.empty((len(indices), len(scene.rig), S, S, 3), dtype=np.uint8)
        for f in range(len(indices)):
            for v, cam in enumerate(scene.rig):
                images[f, v] = render_view(cam.with_affine(crops[f, v], S, S), joints[f], scene.skeleton,
                                           scene.occluders, scene.style)
        weights = np.where(visible, 1.0, np.where(in_image, occluded_weight, 0.0))
        return cls(images, crops, heat, labelled, weights, visible, scene.rig, spec, **kwargs)

    @classmethod
    def from_bag(cls, path: str | Path, spec: CropSpec | None = None, labels: str | Path | None = None,
                 max_frames: int | None = None, **kwargs) -> MultiViewDataset:
        """Crops of a bag's frames, labelled by its 2D ground truth or by a pseudo-label ``.npz``.

        labels: ``harvest.save_labels`` output (keypoints_2d (F, V, J, 2), weights (F, V, J), stamps_ns
        (F,)), matched to the bag by stamp. Without it the bag's ``/human_pose_2d`` topics are used
        (z = visibility). Raises MvposeError naming the bag when neither gives labels.
        """
        from mvpose_ros.io.bag_reader import BagReader
        from mvpose_ros.training.harvest import load_labels

        spec = spec or CropSpec()
        table = load_labels(labels) if labels is not None else None
        by_stamp = {} if table is None else {int(s): k for k, s in enumerate(table["stamps_ns"])}
        images, keypoints, weights, visibility = [], [], [], []
        with BagReader(path) as reader:
            rig = reader.rig
            for frame in reader.frames():
                if max_frames is not None and len(images) >= max_frames:
                    break
                if table is not None:
                    k = by_stamp.get(int(frame.stamp_ns))
                    if k is None:
                        continue
                    uv, w = table["keypoints_2d"][k], table["weights"][k]
                    vis = w > 0
                elif frame.keypoints_2d is not None:
                    uv, vis = frame.keypoints_2d, np.nan_to_num(frame.visibility) > 0
                    w = np.isfinite(uv).all(-1).astype(np.float64)
                else:
                    raise MvposeError(f"bag '{path}' has no 2D ground truth topics; pass labels from 'mvpose harvest'")
                if not (w > 0).any(axis=-1).all():
                    continue  # a view without any label cannot place its crop
                images.append(frame.images)
                keypoints.append(np.where((w > 0)[..., None], uv, np.nan))
                weights.append(w)
                visibility.append(vis)
        if not images:
            raise MvposeError(f"bag '{path}': no frame has labels in every view")
        keypoints = np.stack(keypoints)
        centers, sides = person_boxes(keypoints, spec.margin, spec.min_box_px)
        crops, heat = spec.affines(centers, sides)
        S = spec.input_size
        out = np.empty((len(images), len(rig), S, S, 3), dtype=np.uint8)
        for f, views in enumerate(images):
            for v, image in enumerate(views):
                out[f, v] = cv2.warpAffine(image, crops[f, v], (S, S), flags=cv2.INTER_LINEAR,
                                           borderMode=cv2.BORDER_CONSTANT)
        return cls(out, crops, heat, keypoints, np.stack(weights), np.stack(visibility), rig, spec, **kwargs)

    @classmethod
    def concat(cls, parts: Sequence[MultiViewDataset]) -> MultiViewDataset:
        """One dataset from several with the same views, joints and crop spec (rigs kept per group)."""
        if not parts:
            raise MvposeError("multi-view dataset: nothing to concatenate")
        if len({(p.num_views, p.num_joints, p.spec) for p in parts}) != 1:
            raise MvposeError("multi-view dataset: parts differ in views, joints or crop spec")
        cat = [np.concatenate([getattr(p, name) for p in parts]) for name in
               ("images", "crop_affines", "heatmap_affines", "keypoints_2d", "weights", "visibility")]
        rigs = [r for p in parts for r in p.rigs]
        return cls(*cat, rigs, parts[0].spec, parts[0].augment, parts[0].seed)
