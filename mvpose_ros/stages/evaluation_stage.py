"""The 2D stage of ``mvpose eval`` and ``mvpose demo`` for the image sources: the graph's own choice
(``heatmap_sources.SetHeatmapSource``, as fusion_node runs it) built from the evaluation's options.

It sits in stages because it builds detectors and networks; io's evaluation (``io.bag_evaluation``) and
the core's (``core.evaluation.methods.evaluate``) take it as an argument and run it on each frame's images.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["SHIPPED_CHECKPOINT", "CROPS", "checkpoint_input_size", "GroundTruthBoxes", "FusedStage",
           "build_evaluation_stage"]

#: The small fusion model shipped with the package (``bench/train_small_model.py``).
SHIPPED_CHECKPOINT = Path(__file__).resolve().parents[1] / "data" / "models" / "fusion_small_h36m.pt"
_DEFAULT_INPUT = 256
#: Where the network looks: square person crops around each view's ground-truth 2D joints (the
#: evaluation protocol of the paper's Human3.6M tables, and how the shipped model was trained), the whole
#: image resized, or crops placed without ground truth as fusion_node can (``stages.person_crops``:
#: BlazePose's person detector, or the pose tracked from the previous frames).
CROPS = ("ground_truth", "whole", "detector", "tracked")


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


class GroundTruthBoxes:
    """Crop boxes around the frame's 3D ground truth projected into each view (``margin`` x the joints'
    extent, as in training: ``core.fusion.inputs.person_boxes``): the paper's H36M protocol, evaluation only.
    """

    def __init__(self, margin: float = 1.25) -> None:
        self.margin = margin

    def __call__(self, cameras: Sequence, images: Sequence[np.ndarray], ground_truth: np.ndarray | None) -> tuple:
        from mvpose_ros.core.fusion.inputs import person_boxes

        if ground_truth is None:
            raise MvposeError("network crops 'ground_truth' need the frame's 3D ground truth")
        uv = np.stack([c.project(np.asarray(ground_truth, dtype=np.float64)) for c in cameras])  # (V, J, 2)
        return person_boxes(uv, self.margin, 32.0)

    def observe(self, cameras: Sequence, uv: np.ndarray, confidence: np.ndarray) -> None:
        """Nothing to track: every frame has its ground truth."""

    def counts(self) -> dict:
        return {}


class FusedStage:
    """An image source's stage with the training-free epipolar fusion on its whole-image grids (BlazePose)."""

    def __init__(self, stage, reduce: str) -> None:
        from mvpose_ros.stages.heatmap_sources import EpipolarFuser

        self.stage, self.fuse = stage, EpipolarFuser(reduce)

    def grid_camera(self, camera):
        return self.stage.grid_camera(camera)

    def __call__(self, grids: Sequence, images=None, ground_truth=None, stamp_ns: int = 0) -> np.ndarray:
        return self.fuse(self.stage(grids, images, ground_truth, stamp_ns), grids)

    def close(self) -> None:
        self.stage.close()


def build_evaluation_stage(source: str, heatmap_size: tuple[int, int], sigma: float, checkpoint: str | None = None,
                           input_size: int | None = None, min_confidence: float = 0.3,
                           crop: str = "ground_truth", fusion: str | None = None, box_step: float = 0.0) -> tuple:
    """(``SetHeatmapSource``, what the report records about it) of an image source (``blazepose`` |
    ``network``); (None, {}) for the rendered ones.

    network: ``checkpoint`` (default the shipped model) on ``crop`` (``CROPS``: ``GroundTruthBoxes``, BlazePose's
    person detector or the tracked pose, ``stages.person_crops``, or the whole image) resized to ``input_size``
    (default: what the checkpoint was built for, ``checkpoint_input_size``), heatmaps on ``heatmap_size``
    grids for crops; ``fusion`` (``NETWORK_FUSIONS``, default the checkpoint's learned layer) on the crops'
    grids; ``box_step`` snaps the crops (heatmap px, 0 = exact). blazepose: MediaPipe on each view, joints
    below ``min_confidence`` get empty maps, fusion 'none' (default), 'sum' or 'max' on the whole-image grids.
    Raises MvposeError naming the option that is wrong.
    """
    from mvpose_ros.core.evaluation.methods import IMAGE_SOURCES, SOURCES
    from mvpose_ros.stages.heatmap_sources import NETWORK_FUSIONS, SetHeatmapSource
    from mvpose_ros.stages.person_crops import CropNetwork, DetectorBoxes, TrackedBoxes

    if source in SOURCES:
        if checkpoint:
            raise MvposeError(f"option --checkpoint applies to --source network only, got --source {source}")
        if fusion is not None:
            raise MvposeError(f"option --fusion applies to the image sources blazepose/network, got --source {source}")
        return None, {}
    if source not in IMAGE_SOURCES:
        raise MvposeError(f"option --source must be one of {list(SOURCES + IMAGE_SOURCES)}, got '{source}'")
    if source == "blazepose":
        if checkpoint:
            raise MvposeError("option --checkpoint applies to --source network only, got --source blazepose")
        fusion = fusion or "none"
        if fusion not in ("none", "sum", "max"):
            raise MvposeError(f"option --fusion for --source blazepose must be none, sum or max, got '{fusion}'")
        stage = SetHeatmapSource("blazepose", heatmap_size, sigma, min_confidence=min_confidence)
        info = {"heatmap_size": list(stage.heatmap_size), "min_confidence": float(min_confidence), "fusion": fusion}
        return (stage if fusion == "none" else FusedStage(stage, fusion)), info
    fusion = fusion or "learned"
    if fusion not in NETWORK_FUSIONS:
        raise MvposeError(f"option --fusion must be one of {list(NETWORK_FUSIONS)}, got '{fusion}'")
    if crop not in CROPS:
        raise MvposeError(f"option --crop must be one of {list(CROPS)}, got '{crop}'")
    path = Path(checkpoint) if checkpoint else SHIPPED_CHECKPOINT
    if not path.is_file():
        raise MvposeError(f"option --checkpoint: '{path}' does not exist")
    side = int(input_size) if input_size else checkpoint_input_size(path)
    if side < 8:
        raise MvposeError(f"option --input-size must be >= 8, got {side}")
    stage = SetHeatmapSource("network", heatmap_size, sigma, checkpoint=str(path), input_size=(side, side),
                             fusion=fusion)
    info = {"checkpoint": str(path), "input_size": [side, side], "crop": crop, "fusion": fusion,
            "network_heatmap_size": list(stage.network.heatmap_size)}
    if crop == "whole":
        return stage, info | {"heatmap_size": list(stage.network.heatmap_size)}
    if crop == "ground_truth":
        boxes = GroundTruthBoxes()
    else:
        boxes = DetectorBoxes() if crop == "detector" else TrackedBoxes(DetectorBoxes())
    info |= {"heatmap_size": list(heatmap_size), "box_step": float(box_step)}
    return CropNetwork(stage.network, heatmap_size, boxes, box_step), info
