"""BlazePose's landmark model run directly on one person's rotated crop, mapped back to the image.

The model (``pose_landmark_full.tflite``) takes a 256x256 RGB crop in [0, 1] (``PersonRoi``: the person
upright in the crop) and gives 39 landmarks as (x, y, z, visibility, presence) in crop pixels (logits for
the last two), a pose score in [0, 1] (is a person in the crop), a segmentation and (64, 64, 39) heatmap
logits. Landmarks 0-32 are the 33 body landmarks (``skeleton.BLAZEPOSE33``, mapped to H36M17 by
``joint_maps.BLAZEPOSE33_TO_H36M17``); 33 and 34 are the auxiliary hip centre and full-body scale point,
the same two points the detector gives, from which the next frame's crop is made (tracking); 35-38 are
not used by MediaPipe's graph and not here. Measured on 12 views of the shared clip (median, as a share
of the hip-to-scale-point distance): landmark 33 lies 0.002 from the mid-hip point of landmarks 23/24,
34 lies 0.10 from the detector's scale point; 35-38 are 0.57 or more from the detector's shoulder points.

Heatmap convention: heatmap cell (c, r) stands for crop position (4c, 4r) in edge coordinates (0 at the
crop's left edge), i.e. crop pixel (4c - 0.5, 4r - 0.5), as MediaPipe's heatmap refinement reads it.
Measured on the shared Pose2Sim clip, the heatmaps' local centroids lie a median 0.3 and 0.5 crop px
(x, y) above-left of the regressed landmarks with this convention; a cell-centre convention (4c + 1.5)
would put them 1.5 px below-right. As MediaPipe does, each landmark is moved to the sigmoid-weighted
centroid of a 7x7 window of its heatmap around it when the window's peak is at least 0.5.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from mvpose_ros.core.detectors.litert import LANDMARK_MODEL, TfliteModel, shipped_model_path
from mvpose_ros.core.detectors.pose_detector import PersonRoi, check_rgb
from mvpose_ros.core.heatmaps.maps import apply_affine, compose_affine, invert_affine, resize_affine
from mvpose_ros.core.joint_maps import BLAZEPOSE33_TO_H36M17, JointMap
from mvpose_ros.errors import MvposeError

__all__ = [
    "CROP_SIZE",
    "HEATMAP_SIZE",
    "LandmarkModel",
    "PersonLandmarks",
    "grid_heatmaps",
    "refine_from_heatmaps",
]

CROP_SIZE = 256
HEATMAP_SIZE = 64
NUM_LANDMARKS = 39
NUM_BODY = 33
AUX_HIP, AUX_SCALE = 33, 34
_REFINE_KERNEL = 7
_REFINE_MIN_CONFIDENCE = 0.5
#: crop pixels -> heatmap cells (see the module docstring).
CROP_TO_HEATMAP = np.array([[HEATMAP_SIZE / CROP_SIZE, 0.0, 0.5 * HEATMAP_SIZE / CROP_SIZE],
                            [0.0, HEATMAP_SIZE / CROP_SIZE, 0.5 * HEATMAP_SIZE / CROP_SIZE]])


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(x, -80.0, 80.0)))


def refine_from_heatmaps(points: np.ndarray, heatmaps: np.ndarray, kernel: int = _REFINE_KERNEL,
                         min_confidence: float = _REFINE_MIN_CONFIDENCE) -> np.ndarray:
    """Move each point to its heatmap's weighted centroid over a ``kernel`` window around it.

    points : (J, 2) heatmap cells; heatmaps : (J, h, w) values in [0, 1]. A point whose window peaks below
    ``min_confidence`` (or lies off the map) is kept. Returns (J, 2) heatmap cells.
    """
    J, h, w = heatmaps.shape
    cell = np.floor(points + 0.5).astype(np.int64)  # the cell containing the point (cells centred on integers)
    offsets = np.arange(kernel) - kernel // 2
    cols = cell[:, 0, None, None] + offsets[None, None, :]  # (J, 1, k)
    rows = cell[:, 1, None, None] + offsets[None, :, None]  # (J, k, 1)
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)  # (J, k, k)
    values = heatmaps[np.arange(J)[:, None, None], np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)] * inside
    total = values.sum(axis=(1, 2))
    on_map = (cell[:, 0] >= 0) & (cell[:, 0] < w) & (cell[:, 1] >= 0) & (cell[:, 1] < h)
    refine = on_map & (values.max(axis=(1, 2)) >= min_confidence) & (total > 0)
    safe = np.where(total > 0, total, 1.0)
    centroid = np.stack([(values * cols).sum(axis=(1, 2)) / safe, (values * rows).sum(axis=(1, 2)) / safe], axis=-1)
    return np.where(refine[:, None], centroid, points)


@dataclass(frozen=True)
class PersonLandmarks:
    """The landmark model's result on one person's crop; image pixels throughout.

    landmarks (39, 2) image px; z (39,) relative depth in crop px (MediaPipe's scale); visibility and
    presence (39,) in [0, 1]; pose_score in [0, 1]; roi the crop it came from; heatmaps (39, 64, 64)
    float32 sigmoid values; image_to_heatmap (2, 3) image px -> heatmap cells.
    """

    landmarks: np.ndarray
    z: np.ndarray
    visibility: np.ndarray
    presence: np.ndarray
    pose_score: float
    roi: PersonRoi
    heatmaps: np.ndarray
    image_to_heatmap: np.ndarray

    @cached_property
    def h36m17(self) -> tuple[np.ndarray, np.ndarray]:
        """(17, 2) image px and (17,) confidences (visibility) in H36M17 order."""
        return BLAZEPOSE33_TO_H36M17(self.landmarks[:NUM_BODY], self.visibility[:NUM_BODY])

    def next_roi(self) -> PersonRoi:
        """The crop for the next frame, from the auxiliary hip-centre and scale landmarks (BlazePose tracking)."""
        return PersonRoi.from_keypoints(self.landmarks[AUX_HIP], self.landmarks[AUX_SCALE])

    def body_box(self, min_visibility: float = 0.5) -> np.ndarray:
        """(4,) (x0, y0, x1, y1) image px around the body landmarks of at least ``min_visibility``."""
        visible = self.visibility[:NUM_BODY] >= min_visibility
        points = self.landmarks[:NUM_BODY][visible] if visible.sum() >= 2 else self.landmarks[:NUM_BODY]
        return np.concatenate([points.min(axis=0), points.max(axis=0)])


class LandmarkModel:
    """BlazePose's 'full' landmark model on rotated person crops; see the module docstring.

    model : a .tflite path (default: the one inside mediapipe); num_threads : LiteRT's.
    """

    def __init__(self, model: Path | None = None, num_threads: int = 1) -> None:
        self.model = TfliteModel(model or shipped_model_path(LANDMARK_MODEL), num_threads)
        expected = [(1, NUM_LANDMARKS * 5), (1, 1), (1, CROP_SIZE, CROP_SIZE, 1),
                    (1, HEATMAP_SIZE, HEATMAP_SIZE, NUM_LANDMARKS)]
        if self.model.input_shape != (1, CROP_SIZE, CROP_SIZE, 3) or self.model.output_shapes[:4] != expected:
            raise MvposeError(f"landmark model '{self.model.path}' has input {self.model.input_shape} and outputs "
                              f"{self.model.output_shapes}, expected (1, 256, 256, 3) and {expected}")

    @staticmethod
    def crop(image: np.ndarray, roi: PersonRoi) -> tuple[np.ndarray, np.ndarray]:
        """The (256, 256, 3) uint8 crop of ``roi`` (edges replicated beyond the image) and its crop -> image affine."""
        crop_to_image = roi.crop_to_image(CROP_SIZE)
        crop = cv2.warpAffine(image, invert_affine(crop_to_image), (CROP_SIZE, CROP_SIZE), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)
        return crop, crop_to_image

    def run(self, image: np.ndarray, roi: PersonRoi) -> PersonLandmarks:
        """Landmarks of the person in ``roi`` of ``image`` (H, W, 3) uint8 RGB."""
        check_rgb(image)
        crop, crop_to_image = self.crop(image, roi)
        raw, flag, _, heat = self.model(crop[None].astype(np.float32) * np.float32(1.0 / 255.0))[:4]
        raw = raw.reshape(NUM_LANDMARKS, 5).astype(np.float64)
        heatmaps = np.ascontiguousarray(np.moveaxis(_sigmoid(heat[0]), -1, 0), dtype=np.float32)  # (39, 64, 64)
        cells = apply_affine(CROP_TO_HEATMAP, raw[None, :, :2] - 0.5)[0]  # model: crop edge coordinates
        cells = refine_from_heatmaps(cells, heatmaps)
        heatmap_to_image = compose_affine(crop_to_image, invert_affine(CROP_TO_HEATMAP))
        landmarks = apply_affine(heatmap_to_image, cells[None])[0]
        return PersonLandmarks(landmarks=landmarks, z=raw[:, 2], visibility=_sigmoid(raw[:, 3]),
                               presence=_sigmoid(raw[:, 4]), pose_score=float(np.clip(flag.reshape(-1)[0], 0, 1)),
                               roi=roi, heatmaps=heatmaps, image_to_heatmap=invert_affine(heatmap_to_image))


def grid_heatmaps(person: PersonLandmarks, image_size: tuple[int, int], grid_size: tuple[int, int],
                  joint_map: JointMap = BLAZEPOSE33_TO_H36M17, min_confidence: float = 0.0) -> np.ndarray:
    """The person's heatmaps on a heatmap grid covering the whole image, one map per target joint.

    A joint of one source landmark is that landmark's heatmap resampled onto the grid. A composite joint
    (e.g. pelvis = mid-hips) is the weighted mean of its sources' heatmaps, each shifted so its landmark
    lands on the composite point: one peak at the joint, as wide as its sources' maps. Each map is scaled
    by the joint's confidence (the minimum visibility of its sources) and is zero below ``min_confidence``.
    image_size, grid_size : (width, height). Returns (J, grid height, grid width) float32.
    """
    if min(image_size) < 1 or min(grid_size) < 2:
        raise MvposeError(f"image and heatmap grid sizes must be positive, got {image_size} and {grid_size}")
    points, confidence = joint_map(person.landmarks[:NUM_BODY], person.visibility[:NUM_BODY])
    amplitude = np.where((confidence >= min_confidence) & np.isfinite(points).all(axis=-1), confidence, 0.0)
    grid_to_heatmap = compose_affine(person.image_to_heatmap, resize_affine(grid_size, image_size))
    maps = np.zeros((joint_map.target.num_joints, grid_size[1], grid_size[0]), dtype=np.float32)
    for t, entry in enumerate(joint_map.sources):  # one warp per (joint, source landmark): ~25, none per pixel
        if amplitude[t] <= 0.0:
            continue
        for i, w in entry:
            A = grid_to_heatmap.copy()
            A[:, 2] += person.image_to_heatmap[:, :2] @ (person.landmarks[i] - points[t])  # composite -> source
            maps[t] += np.float32(w * amplitude[t]) * cv2.warpAffine(
                person.heatmaps[i], A, grid_size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    return maps
