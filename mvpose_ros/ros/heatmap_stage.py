"""fusion_node's 2D stage: the heatmap source its parameters name, optional epipolar fusion, and time spent.

The stage takes a set's messages as they come (Image or CompressedImage messages, decoded to RGB here,
once per image, where the 2D work runs) and the heatmap
grid cameras of its views; ``seconds`` sums, over the sets it answered, the time in the source
(decoding included) and in the epipolar fusion, for the node's status.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.image_codec import decode_compressed
from mvpose_ros.ros.convert import camera_to_camera_info, image_to_array
from mvpose_ros.stages.heatmap_sources import EpipolarFuser, SetHeatmapSource, image_rgb8

__all__ = ["HeatmapStage", "ImageError"]


class ImageError(MvposeError):
    """An image of a set that cannot be decoded; ``view`` is its index in the set (the node counts that camera)."""

    def __init__(self, message: str, view: int) -> None:
        super().__init__(message)
        self.view = view


class HeatmapStage:
    """``SetHeatmapSource`` + ``EpipolarFuser`` from fusion_node's validated parameter values ``p``."""

    def __init__(self, p: dict) -> None:
        try:
            self.source = SetHeatmapSource(p["source"], (p["heatmap_width"], p["heatmap_height"]), p["sigma"],
                                           p["checkpoint"], (p["input_width"], p["input_height"]), p["corruption"],
                                           p["corruption_seed"], p["min_confidence"], p["crop"], p["network_fusion"],
                                           p["box_step"])
        except MvposeError as exc:
            raise MvposeError(f"fusion_node: {exc}") from exc
        self.fuse = EpipolarFuser(p["epipolar"]) if p["epipolar"] != "none" else None
        self.seconds = {"source": 0.0, "epipolar": 0.0}

    @property
    def needs_images(self) -> bool:
        """Whether a set must carry its images (the ground truth needs none)."""
        return self.source.needs_images

    def grid_view(self, camera: Camera) -> tuple:
        """(the camera of the heatmap grid the source draws on, its CameraInfo) for an image camera.

        Meant as a ``CameraCache`` derive: the CameraInfo is built once and only restamped per set.
        """
        grid = self.source.grid_camera(camera)
        return grid, camera_to_camera_info(grid)

    @staticmethod
    def decode(msg, topic: str) -> np.ndarray:
        """(H, W, 3) uint8 RGB of an Image or CompressedImage on ``topic`` (the raw topic; a compressed one is
        named ``<topic>/compressed`` as image_transport names it). Raises MvposeError naming the topic.
        """
        if hasattr(msg, "format"):
            return decode_compressed(np.frombuffer(msg.data, dtype=np.uint8), msg.format, f"{topic}/compressed")
        return image_rgb8(image_to_array(msg, topic), msg.encoding, topic)

    def __call__(self, grids: Sequence[Camera], images: Sequence[tuple[object, str]] | None,
                 ground_truth: np.ndarray | None, stamp_ns: int) -> np.ndarray:
        """(V, J, h, w) heatmaps of one set on ``grids``, from its (Image or CompressedImage, topic) pairs or its
        ground truth.

        Raises MvposeError naming the topic of an image that cannot be decoded or the source's error.
        """
        tic = time.perf_counter()
        pixels = None
        if images is not None:
            pixels = []
            for view, (msg, topic) in enumerate(images):
                try:
                    pixels.append(self.decode(msg, topic))
                except MvposeError as exc:
                    raise ImageError(str(exc), view) from exc
        maps = self.source(grids, pixels, ground_truth, stamp_ns)
        toc = time.perf_counter()
        maps = self.fuse(maps, grids) if self.fuse is not None else maps
        self.seconds["source"] += toc - tic
        self.seconds["epipolar"] += time.perf_counter() - toc
        return maps

    def crop_counts(self) -> dict:
        """The network's person crops so far (``stages.person_crops`` counters; {} without crops)."""
        return {} if self.source.crops is None else self.source.crops.boxes.counts()

    def close(self) -> None:
        """Release the detector's MediaPipe graphs (a no-op for the other sources)."""
        self.source.close()
