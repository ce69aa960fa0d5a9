"""BlazePose's person detector run directly: SSD anchors, box and keypoint decoding, weighted NMS.

The model (``pose_detection.tflite``) sees the whole frame letterboxed to 224x224 (RGB in [-1, 1], zero
padding) and scores 2,254 anchors: the cell centres of 28x28, 14x14 and 7x7 grids (strides 8, 16 and 32)
with 2, 2 and 6 anchors per cell, all of unit size, so an anchor is just its centre. Each anchor regresses,
in input pixels relative to its centre, a box (centre x, y, width, height) and 4 keypoints: the hip centre,
a point whose distance from it sets the full body's size and direction, the shoulder centre and the same
for the upper body. Overlapping boxes (IoU > 0.3) are merged by their score-weighted mean, MediaPipe's
"weighted" NMS, which keeps one detection per person where plain NMS would jitter between anchors.

A person's crop for the landmark model (``PersonRoi``) is a square centred on the hip centre, 2.5 times
the hip-to-scale-point distance wide, rotated so that this vector points up in the crop: BlazePose's own
convention (a box of twice the distance, enlarged by 1.25). Every coordinate here is in image pixels
with pixel centres at integers (as ``core.heatmaps``); MediaPipe's normalized coordinates map to them as
``u = x W - 0.5``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mvpose_ros.core.detectors.litert import DETECTOR_MODEL, TfliteModel, shipped_model_path
from mvpose_ros.errors import MvposeError

__all__ = [
    "INPUT_SIZE",
    "PersonDetection",
    "PersonDetector",
    "PersonRoi",
    "box_iou",
    "decode_anchors",
    "letterbox_affine",
    "square_tiles",
    "ssd_anchors",
    "weighted_nms",
]

INPUT_SIZE = 224
#: (stride, anchors per cell) of the detector's SSD layers after merging layers of equal stride.
_LAYERS = ((8, 2), (16, 2), (32, 6))
_SCORE_CLIP = 100.0  # logits are clipped to +-this before the sigmoid, as MediaPipe does
#: The crop is this many times the hip-centre -> scale-point distance wide (2 x distance, then x 1.25).
ROI_SCALE = 2.5


def ssd_anchors(input_size: int = INPUT_SIZE) -> np.ndarray:
    """(2254, 2) anchor centres in input pixels (edge coordinates: 0 is the left edge), the model's order.

    Order: layer by layer, row by row, column by column, then the anchors of one cell.
    """
    blocks = []
    for stride, per_cell in _LAYERS:
        cells = int(np.ceil(input_size / stride))
        centres = (np.arange(cells) + 0.5) / cells * input_size
        y, x = np.meshgrid(centres, centres, indexing="ij")
        grid = np.stack([x.ravel(), y.ravel()], axis=-1)
        blocks.append(np.repeat(grid, per_cell, axis=0))
    return np.concatenate(blocks)


def letterbox_affine(image_size: tuple[int, int], input_size: int = INPUT_SIZE) -> tuple[np.ndarray, tuple[int, int]]:
    """Image pixel -> square input pixel (2, 3) affine of the letterbox, and the resized image's (width, height).

    The whole image is scaled to fit (each side rounded to whole pixels) and centred; pixel centres kept.
    """
    w, h = image_size
    if w < 1 or h < 1:
        raise MvposeError(f"image size must be positive, got {image_size}")
    s = input_size / max(w, h)
    size = np.maximum(1, np.round(np.array([w, h]) * s)).astype(int)
    scale = size / np.array([w, h], dtype=np.float64)
    pad = (input_size - size) // 2
    A = np.array([[scale[0], 0.0, 0.5 * scale[0] - 0.5 + pad[0]], [0.0, scale[1], 0.5 * scale[1] - 0.5 + pad[1]]])
    return A, (int(size[0]), int(size[1]))


def decode_anchors(regressors: np.ndarray, logits: np.ndarray, anchors: np.ndarray,
                   min_score: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw outputs -> boxes, keypoints and scores of the anchors scoring at least ``min_score``.

    regressors : (A, 12); logits : (A,) or (A, 1); anchors : (A, 2) (``ssd_anchors``).
    Returns boxes (N, 4) as (x0, y0, x1, y1), keypoints (N, 4, 2), both in input pixels (pixel centres),
    and scores (N,) in [0, 1].
    """
    regressors = np.asarray(regressors, dtype=np.float64).reshape(len(anchors), -1)
    scores = 1.0 / (1.0 + np.exp(-np.clip(np.asarray(logits, dtype=np.float64).reshape(-1), -_SCORE_CLIP,
                                          _SCORE_CLIP)))
    keep = scores >= min_score
    raw, centre, scores = regressors[keep], anchors[keep] - 0.5, scores[keep]  # edge -> pixel-centre coordinates
    mid = raw[:, 0:2] + centre
    half = raw[:, 2:4] / 2.0
    boxes = np.concatenate([mid - half, mid + half], axis=1)
    keypoints = raw[:, 4:12].reshape(-1, 4, 2) + centre[:, None, :]
    return boxes, keypoints, scores


def box_iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """IoU of one (4,) box with (N, 4) boxes, all (x0, y0, x1, y1)."""
    lo = np.maximum(box[:2], boxes[:, :2])
    hi = np.minimum(box[2:], boxes[:, 2:])
    inter = np.prod(np.clip(hi - lo, 0.0, None), axis=1)
    area = np.prod(np.clip(box[2:] - box[:2], 0.0, None))
    areas = np.prod(np.clip(boxes[:, 2:] - boxes[:, :2], 0.0, None), axis=1)
    union = area + areas - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def weighted_nms(boxes: np.ndarray, keypoints: np.ndarray, scores: np.ndarray, iou_threshold: float = 0.3,
                 max_detections: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge overlapping detections: each group (IoU > threshold with its best box) becomes its weighted mean.

    Groups are formed greedily from the best remaining score; boxes and keypoints are the score-weighted
    mean of the group, the score the best one's. Returns boxes (M, 4), keypoints (M, K, 2), scores (M,),
    best first, at most ``max_detections``.
    """
    order = np.argsort(-scores, kind="stable")
    out_boxes, out_points, out_scores = [], [], []
    while order.size and (max_detections is None or len(out_scores) < max_detections):
        overlap = box_iou(boxes[order[0]], boxes[order])
        group, order = order[overlap > iou_threshold], order[overlap <= iou_threshold]
        w = scores[group] / scores[group].sum()
        out_boxes.append(w @ boxes[group])
        out_points.append(np.tensordot(w, keypoints[group], axes=1))
        out_scores.append(scores[group[0]])
    if not out_scores:
        return np.zeros((0, 4)), np.zeros((0,) + keypoints.shape[1:]), np.zeros(0)
    return np.stack(out_boxes), np.stack(out_points), np.array(out_scores)


def square_tiles(image_size: tuple[int, int], fraction: float = 0.5,
                 overlap: float = 0.25) -> list[tuple[int, int, int]]:
    """Overlapping square tiles (x0, y0, side) covering an image, side = ``fraction`` of its short side.

    The detector sees a whole frame at 224 px, so people under about a quarter of a 1920 px frame's
    height are missed (measured on the shared clip); a tile of half the short side shows them 3.5 times
    larger. Tiles overlap by ``overlap`` of their side so a person cut by one is whole in a neighbour.
    """
    w, h = image_size
    if not 0.0 < fraction <= 1.0 or not 0.0 <= overlap < 1.0:
        raise MvposeError(f"tile fraction must be in (0, 1] and overlap in [0, 1), got {fraction!r} and {overlap!r}")
    side = max(1, int(round(min(w, h) * fraction)))

    def starts(length: int) -> np.ndarray:
        count = max(1, int(np.ceil((length - side) / (side * (1.0 - overlap)) - 1e-9)) + 1)
        return np.round(np.linspace(0, max(0, length - side), count)).astype(int)

    return [(int(x), int(y), side) for y in starts(h) for x in starts(w)]


@dataclass(frozen=True)
class PersonRoi:
    """A rotated square crop around one person: centre (2,) and side in image pixels, rotation in radians.

    rotation is the angle (clockwise on screen, image v down) by which the person's up direction leans
    from the image's up; the crop is turned by it so the person stands upright in the crop.
    """

    centre: np.ndarray
    size: float
    rotation: float

    @classmethod
    def from_keypoints(cls, hip_centre: np.ndarray, scale_point: np.ndarray, scale: float = ROI_SCALE) -> PersonRoi:
        """BlazePose's crop: centred on the hip centre, ``scale`` x the distance to the scale point wide."""
        d = np.asarray(scale_point, dtype=np.float64) - np.asarray(hip_centre, dtype=np.float64)
        size = float(np.hypot(*d)) * scale
        if not np.isfinite(size) or size <= 1.0:
            raise MvposeError(f"person crop from keypoints {hip_centre} -> {scale_point} is degenerate")
        rotation = np.pi / 2.0 - np.arctan2(-d[1], d[0])
        rotation = float((rotation + np.pi) % (2.0 * np.pi) - np.pi)
        return cls(np.asarray(hip_centre, dtype=np.float64), size, rotation)

    def crop_to_image(self, crop_size: int) -> np.ndarray:
        """(2, 3) affine from crop pixels of a ``crop_size`` square to image pixels (pixel centres)."""
        c, s = np.cos(self.rotation), np.sin(self.rotation)
        M = np.array([[c, -s], [s, c]]) * (self.size / crop_size)
        origin = self.centre + M @ np.full(2, 0.5 - crop_size / 2.0)
        return np.concatenate([M, origin[:, None]], axis=1)

    def corners(self) -> np.ndarray:
        """(4, 2) image pixels of the crop's corners."""
        A = self.crop_to_image(1)
        unit = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
        return unit @ A[:, :2].T + A[:, 2]


@dataclass(frozen=True)
class PersonDetection:
    """One detected person: box (4,) (x0, y0, x1, y1) and keypoints (4, 2) in image pixels, score in [0, 1]."""

    box: np.ndarray
    keypoints: np.ndarray
    score: float

    def roi(self) -> PersonRoi:
        """The landmark model's crop for this person (hip centre -> full-body scale point)."""
        return PersonRoi.from_keypoints(self.keypoints[0], self.keypoints[1])


class PersonDetector:
    """Several people per RGB image with BlazePose's detector; see the module docstring.

    min_score : anchor score threshold; iou_threshold : weighted-NMS overlap; max_people : detections
    kept, best first; model : a .tflite path (default: the one inside mediapipe); num_threads : LiteRT's.
    """

    def __init__(self, min_score: float = 0.5, iou_threshold: float = 0.3, max_people: int = 10,
                 model: Path | None = None, num_threads: int = 1) -> None:
        for name, value in (("min_score", min_score), ("iou_threshold", iou_threshold)):
            if not 0.0 <= float(value) <= 1.0:
                raise MvposeError(f"person detector parameter '{name}' must be in [0, 1], got {value!r}")
        if int(max_people) < 1:
            raise MvposeError(f"person detector parameter 'max_people' must be >= 1, got {max_people!r}")
        self.min_score, self.iou_threshold, self.max_people = float(min_score), float(iou_threshold), int(max_people)
        self.model = TfliteModel(model or shipped_model_path(DETECTOR_MODEL), num_threads)
        self.anchors = ssd_anchors()
        if self.model.output_shapes[0][1] != len(self.anchors):
            raise MvposeError(f"detector '{self.model.path}' scores {self.model.output_shapes[0][1]} anchors, "
                              f"expected {len(self.anchors)}")

    def input_tensor(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(1, 224, 224, 3) float32 in [-1, 1] of the letterboxed image, and its image -> input affine."""
        A, (w, h) = letterbox_affine((image.shape[1], image.shape[0]))
        tensor = np.full((1, INPUT_SIZE, INPUT_SIZE, 3), -1.0, dtype=np.float32)  # zero padding, i.e. -1
        x0, y0 = int(round(A[0, 2] - 0.5 * A[0, 0] + 0.5)), int(round(A[1, 2] - 0.5 * A[1, 1] + 0.5))
        resized = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
        tensor[0, y0:y0 + h, x0:x0 + w] = resized.astype(np.float32) * np.float32(2.0 / 255.0) - np.float32(1.0)
        return tensor, A

    def detect(self, image: np.ndarray, tile: tuple[int, int, int] | None = None) -> list[PersonDetection]:
        """People in ``image`` (H, W, 3) uint8 RGB, best score first, in image pixels.

        tile : (x0, y0, side) to look only inside that square of the image (``square_tiles``).
        """
        check_rgb(image)
        if tile is not None:
            x0, y0, side = (int(v) for v in tile)
            found = self.detect(np.ascontiguousarray(image[y0:y0 + side, x0:x0 + side]))
            shift = np.array([x0, y0], dtype=np.float64)
            return [PersonDetection(d.box + np.tile(shift, 2), d.keypoints + shift, d.score) for d in found]
        tensor, A = self.input_tensor(image)
        regressors, logits = self.model(tensor)
        boxes, points, scores = decode_anchors(regressors[0], logits[0], self.anchors, self.min_score)
        boxes, points, scores = weighted_nms(boxes, points, scores, self.iou_threshold, self.max_people)
        scale, offset = np.diag(A[:, :2]), A[:, 2]
        boxes = (boxes - np.tile(offset, 2)) / np.tile(scale, 2)
        points = (points - offset) / scale
        return [PersonDetection(b, p, float(s)) for b, p, s in zip(boxes, points, scores)]


def check_rgb(image: np.ndarray) -> None:
    """MvposeError unless ``image`` is an (H, W, 3) uint8 array."""
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise MvposeError(f"BlazePose input must be an (H, W, 3) uint8 RGB image, got "
                          f"{getattr(image, 'dtype', type(image))} {getattr(image, 'shape', '')}")
