"""The 2D stage of ``mvpose eval`` and ``mvpose demo`` for the image sources: the graph's own choice
(``heatmap_sources.SetHeatmapSource``, as fusion_node runs it) built from the evaluation's options.

It sits in stages because it builds detectors and networks; io's evaluation (``io.bag_evaluation``) and
the core's (``core.evaluation.methods.evaluate``) take it as an argument and run it on each frame's images.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["SHIPPED_CHECKPOINT", "CROPS", "checkpoint_input_size", "GroundTruthCrops", "build_evaluation_stage"]

#: The small fusion model shipped with the package (``bench/train_small_model.py``).
SHIPPED_CHECKPOINT = Path(__file__).resolve().parents[1] / "data" / "models" / "fusion_small_h36m.pt"
_DEFAULT_INPUT = 256
#: Where the network looks: square person crops around each view's ground-truth 2D joints (the
#: evaluation protocol of the paper's Human3.6M tables, and how the shipped model was trained), or the
#: whole image resized (what fusion_node does live, with no person detector).
CROPS = ("ground_truth", "whole")


def checkpoint_input_size(checkpoint: str | Path) -> int:
    """The square input side a checkpoint's fusion layer was built for (its heatmap side x the backbone's stride).

    256 for a backbone-only model. Raises MvposeError for an unreadable checkpoint.
    """
    from mvpose_ros.core.fusion.backbone import BackboneConfig
    from mvpose_ros.core.fusion.checkpoints import read_checkpoint

    config = read_checkpoint(checkpoint)["config"]
    fusion = config.get("fusion") or {}
    size = fusion.get("heatmap_size") if isinstance(fusion, dict) else None
    if not size:
        return _DEFAULT_INPUT
    try:
        stride = BackboneConfig(**config["backbone"]).stride
        return int(size[0]) * int(stride)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise MvposeError(f"checkpoint '{checkpoint}': field 'config' has no usable backbone/fusion sizes "
                          f"({exc})") from exc


class GroundTruthCrops:
    """The network on square person crops placed by the ground truth, its heatmaps warped onto whole-image grids.

    Each view's crop is the box around the frame's 3D ground truth projected into it (``margin`` x the
    joints' extent, as in training: ``core.fusion.inputs.person_boxes``), resized to the network's input;
    the network (``heatmap_sources.NetworkSource``, its fusion layer given the crops' heatmap cameras) sees
    only the pixels. Its (J, h, w) crop heatmaps are resampled onto the fixed ``heatmap_size`` grid over the
    whole image (``grid_camera``), zero outside the crop, so the 3D stage works as with any other source.
    """

    def __init__(self, network, heatmap_size: tuple[int, int], margin: float = 1.25) -> None:
        self.network, self.heatmap_size, self.margin = network, (int(heatmap_size[0]), int(heatmap_size[1])), margin
        self._cameras: dict[tuple, object] = {}

    def grid_camera(self, camera):
        """The whole-image heatmap grid of an image camera (remembered, to find the image camera again)."""
        from mvpose_ros.core.heatmaps.grid import heatmap_camera
        from mvpose_ros.stages.heatmap_sources import camera_key

        grid = heatmap_camera(camera, *self.heatmap_size)
        self._cameras[camera_key(grid)] = camera
        return grid

    def __call__(self, grids: Sequence, images: Sequence[np.ndarray] | None = None,
                 ground_truth: np.ndarray | None = None, stamp_ns: int = 0) -> np.ndarray:
        """(V, J, h, w) float32 heatmaps on ``grids`` from the crops of RGB ``images``."""
        from mvpose_ros.core.fusion.inputs import CropSpec, person_boxes
        from mvpose_ros.core.heatmaps.maps import compose_affine, invert_affine, resize_affine
        from mvpose_ros.stages.heatmap_sources import camera_key

        if ground_truth is None:
            raise MvposeError(f"network crops need the frame's 3D ground truth (stamp {stamp_ns} ns)")
        cameras = [self._cameras[camera_key(g)] for g in grids]
        side, hw = self.network.input_size[0], self.network.heatmap_size[0]
        uv = np.stack([c.project(np.asarray(ground_truth, dtype=np.float64)) for c in cameras])  # (V, J, 2)
        centres, sides = person_boxes(uv, self.margin, 32.0)
        crop, to_heatmap = CropSpec(input_size=side, heatmap_size=hw).affines(centres, sides)
        crops = [cv2.warpAffine(np.asarray(im), A, (side, side), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT) for im, A in zip(images, crop)]
        maps = self.network(crops, [c.with_affine(A, side, side) for c, A in zip(cameras, crop)])  # (V, J, hh, hw)
        out = []
        for view, (camera, grid) in enumerate(zip(cameras, grids)):
            back = compose_affine(resize_affine((camera.width, camera.height), (grid.width, grid.height)),
                                  invert_affine(to_heatmap[view]))  # crop heatmap px -> whole-image grid px
            warped = cv2.warpAffine(np.ascontiguousarray(np.moveaxis(maps[view], 0, -1)), back.astype(np.float32),
                                    (grid.width, grid.height), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            out.append(np.moveaxis(warped.reshape(grid.height, grid.width, -1), -1, 0))
        return np.stack(out).astype(np.float32)

    def close(self) -> None:
        """Nothing to release (the model is plain torch)."""


def build_evaluation_stage(source: str, heatmap_size: tuple[int, int], sigma: float, checkpoint: str | None = None,
                           input_size: int | None = None, min_confidence: float = 0.3,
                           crop: str = "ground_truth") -> tuple:
    """(``SetHeatmapSource``, what the report records about it) of an image source (``blazepose`` |
    ``network``); (None, {}) for the rendered ones.

    network: ``checkpoint`` (default the shipped model) on ``crop`` (``CROPS``: ``GroundTruthCrops``, or the
    whole image as fusion_node) resized to ``input_size`` (default: what the checkpoint was built for,
    ``checkpoint_input_size``), heatmaps on ``heatmap_size`` grids for crops. blazepose: MediaPipe on each view,
    joints below ``min_confidence`` get empty maps. Raises MvposeError naming the option that is wrong.
    """
    from mvpose_ros.core.evaluation.methods import IMAGE_SOURCES, SOURCES
    from mvpose_ros.stages.heatmap_sources import SetHeatmapSource

    if source in SOURCES:
        if checkpoint:
            raise MvposeError(f"option --checkpoint applies to --source network only, got --source {source}")
        return None, {}
    if source not in IMAGE_SOURCES:
        raise MvposeError(f"option --source must be one of {list(SOURCES + IMAGE_SOURCES)}, got '{source}'")
    if source == "blazepose":
        if checkpoint:
            raise MvposeError("option --checkpoint applies to --source network only, got --source blazepose")
        stage = SetHeatmapSource("blazepose", heatmap_size, sigma, min_confidence=min_confidence)
        return stage, {"heatmap_size": list(stage.heatmap_size), "min_confidence": float(min_confidence)}
    if crop not in CROPS:
        raise MvposeError(f"option --crop must be one of {list(CROPS)}, got '{crop}'")
    path = Path(checkpoint) if checkpoint else SHIPPED_CHECKPOINT
    if not path.is_file():
        raise MvposeError(f"option --checkpoint: '{path}' does not exist")
    side = int(input_size) if input_size else checkpoint_input_size(path)
    if side < 8:
        raise MvposeError(f"option --input-size must be >= 8, got {side}")
    stage = SetHeatmapSource("network", heatmap_size, sigma, checkpoint=str(path), input_size=(side, side))
    info = {"checkpoint": str(path), "input_size": [side, side], "crop": crop,
            "network_heatmap_size": list(stage.network.heatmap_size)}
    if crop == "whole":
        return stage, info | {"heatmap_size": list(stage.network.heatmap_size)}
    return GroundTruthCrops(stage.network, heatmap_size), info | {"heatmap_size": list(heatmap_size)}
