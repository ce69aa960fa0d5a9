"""MediaPipe BlazePose as a 2D keypoint source: 33 landmarks per image, mapped to H36M17.

MediaPipe is optional (``pip install .[blazepose]``, tested with mediapipe 0.10.14) and imported only
when a detector is built. The legacy ``solutions.pose`` graph is used because its models (pose detector
and the 'full' landmark model, ``model_complexity=1``) ship inside the wheel: it runs offline, CPU only.
It finds at most one person per image; several people need another detector (``core.association``
works on keypoint arrays from any detector).

Pixel convention: MediaPipe's normalized x in [0, 1] spans the image's full width, so the landmark's
pixel is ``u = x W - 0.5`` (pixel centres at integers, as in ``core.heatmaps``); likewise v.

Mapping to H36M17 (``core.joint_maps.BLAZEPOSE33_TO_H36M17``, shared with COCO17), joint by joint:
limbs (hips, knees, ankles, shoulders, elbows, wrists) are BlazePose's joints of the same name;
pelvis = mid-hips (H36M's pelvis is the hip midpoint); thorax = mid-shoulders (about 5 cm below H36M's
thorax); spine = mean of the four hip and shoulder points (between pelvis and thorax); neck_nose = nose;
head = mean of the eyes and ears, the centre of the head at eye level: BlazePose has no crown, so this
is several cm below H36M's head-top site. Confidence of a joint = BlazePose's ``visibility`` of its
source landmarks (the minimum for a composite joint).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from mvpose_ros.core.heatmaps.maps import render_gaussians
from mvpose_ros.core.joint_maps import BLAZEPOSE33_TO_H36M17
from mvpose_ros.core.skeleton import BLAZEPOSE33
from mvpose_ros.errors import MvposeError

__all__ = [
    "BlazePoseDetector",
    "BlazePoseHeatmapSource",
    "Detection",
    "detect_images",
    "keypoints_to_heatmaps",
    "image_to_grid",
    "iter_video_frames",
]

_INSTALL_HINT = "pip install .[blazepose]  (mediapipe==0.10.14)"


@dataclass(frozen=True)
class Detection:
    """One image's result; no person found: all NaN with confidence 0.

    landmarks (33, 2) px and visibility (33,) in BlazePose order; keypoints (17, 2) px and confidence (17,)
    in H36M17 order.
    """

    landmarks: np.ndarray
    visibility: np.ndarray
    keypoints: np.ndarray
    confidence: np.ndarray

    @property
    def found(self) -> bool:
        """Whether a person was detected."""
        return bool(np.isfinite(self.landmarks).all())


def _import_pose_solution():
    try:
        from mediapipe.python.solutions import pose
    except ImportError as exc:
        raise MvposeError(f"the BlazePose detector needs MediaPipe, which is not installed: {_INSTALL_HINT}") from exc
    return pose


def _empty() -> Detection:
    lm = np.full((BLAZEPOSE33.num_joints, 2), np.nan)
    kp, conf = BLAZEPOSE33_TO_H36M17(lm, np.zeros(BLAZEPOSE33.num_joints))
    return Detection(lm, np.zeros(BLAZEPOSE33.num_joints), kp, conf)


class BlazePoseDetector:
    """One person's 33 BlazePose landmarks per RGB image; use as a context manager (or ``close()``).

    static_image_mode : True runs the person detector on every image (frames are independent, so results
    can be cached per frame); False tracks between calls (one detector per camera then).
    min_detection_confidence : person detector threshold in [0, 1]. Raises MvposeError when MediaPipe is
    missing or a parameter is out of range.
    """

    def __init__(self, static_image_mode: bool = True, min_detection_confidence: float = 0.5,
                 min_tracking_confidence: float = 0.5) -> None:
        for name, value in (("min_detection_confidence", min_detection_confidence),
                            ("min_tracking_confidence", min_tracking_confidence)):
            if not 0.0 <= float(value) <= 1.0:
                raise MvposeError(f"BlazePose parameter '{name}' must be in [0, 1], got {value!r}")
        pose = _import_pose_solution()
        # model_complexity 1 = the 'full' landmark model, the only one inside the wheel (0 and 2 are downloaded)
        self._pose = pose.Pose(static_image_mode=bool(static_image_mode), model_complexity=1,
                               smooth_landmarks=False, enable_segmentation=False,
                               min_detection_confidence=float(min_detection_confidence),
                               min_tracking_confidence=float(min_tracking_confidence))

    def __enter__(self) -> BlazePoseDetector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release MediaPipe's graph."""
        if self._pose is not None:
            self._pose.close()
            self._pose = None

    def detect(self, image: np.ndarray) -> Detection:
        """Landmarks of the most prominent person in ``image`` (H, W, 3) uint8 RGB, in pixels."""
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise MvposeError(f"BlazePose input must be an (H, W, 3) uint8 RGB image, got {image.dtype} {image.shape}")
        if self._pose is None:
            raise MvposeError("BlazePose detector is closed")
        result = self._pose.process(np.ascontiguousarray(image))
        if result.pose_landmarks is None:
            return _empty()
        h, w = image.shape[:2]
        raw = np.array([(p.x, p.y, p.visibility) for p in result.pose_landmarks.landmark], dtype=np.float64)
        landmarks = raw[:, :2] * (w, h) - 0.5
        visibility = np.clip(raw[:, 2], 0.0, 1.0)
        keypoints, confidence = BLAZEPOSE33_TO_H36M17(landmarks, visibility)
        return Detection(landmarks, visibility, keypoints, confidence)


def detect_images(frames: Iterable, static_image_mode: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Run BlazePose over synchronized frames, each a sequence of V RGB images.

    One detector per view (so tracking mode stays per camera). Returns H36M17 keypoints (F, V, 17, 2) px
    (NaN where no person was found) and confidences (F, V, 17).
    """
    detectors: list[BlazePoseDetector] = []
    points, conf = [], []
    try:
        for images in frames:
            while len(detectors) < len(images):
                detectors.append(BlazePoseDetector(static_image_mode=static_image_mode))
            found = [d.detect(im) for d, im in zip(detectors, images)]
            points.append(np.stack([f.keypoints for f in found]))
            conf.append(np.stack([f.confidence for f in found]))
    finally:
        for d in detectors:
            d.close()
    if not points:
        return np.zeros((0, 0, 17, 2)), np.zeros((0, 0, 17))
    return np.stack(points), np.stack(conf)


def image_to_grid(uv: np.ndarray, image_size: tuple[int, int], grid_size: tuple[int, int]) -> np.ndarray:
    """Image pixels (..., 2) -> pixels of a (width, height) grid covering the whole image (centres kept)."""
    sx = grid_size[0] / image_size[0]
    sy = grid_size[1] / image_size[1]
    uv = np.asarray(uv, dtype=np.float64)
    return np.stack([(uv[..., 0] + 0.5) * sx - 0.5, (uv[..., 1] + 0.5) * sy - 0.5], axis=-1)


def keypoints_to_heatmaps(keypoints: np.ndarray, confidence: np.ndarray, image_size: tuple[int, int],
                          grid_size: tuple[int, int], sigma: float = 2.0) -> np.ndarray:
    """Gaussian heatmaps from detected keypoints, amplitude = confidence.

    keypoints : (..., J, 2) image pixels; confidence : (..., J) in [0, 1] (NaN or a NaN point: empty map);
    image_size, grid_size : (width, height) of the image and of the heatmap grid (the grid covers the whole
    image, as ``Camera.scaled`` / ``heatmap_sources.heatmap_camera`` assume); sigma in grid pixels.
    Returns (..., J, grid height, grid width) float32. Raises MvposeError on bad shapes or sizes.
    """
    keypoints = np.asarray(keypoints, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    if keypoints.ndim < 2 or keypoints.shape[-1] != 2 or confidence.shape != keypoints.shape[:-1]:
        raise MvposeError(f"keypoints must be (..., J, 2) with confidence (..., J), got {keypoints.shape} and "
                          f"{confidence.shape}")
    if min(image_size) < 1 or min(grid_size) < 1:
        raise MvposeError(f"image and grid sizes must be positive, got {image_size} and {grid_size}")
    uv = image_to_grid(keypoints, image_size, grid_size)
    return render_gaussians(uv, grid_size[0], grid_size[1], sigma, np.clip(np.nan_to_num(confidence), 0.0, 1.0))


class BlazePoseHeatmapSource:
    """A heatmap source of the graph's 2D stage: BlazePose on each view's image -> Gaussian heatmaps.

    ``source(images, grids, sigma)``: images V (H, W, 3) uint8 RGB, grids the V heatmap-grid cameras
    (``heatmap_sources.heatmap_camera`` of each image camera, same order), sigma in grid pixels ->
    (V, 17, h, w) float32 H36M17 maps, amplitude = visibility (0 below ``min_confidence``), all-zero maps
    for a view with nobody. One detector per camera name, so ``static_image_mode=False`` tracks per camera.
    ``last`` holds the latest (V, 17, 2) image-pixel keypoints and (V, 17) confidences. Call ``close()``.
    """

    def __init__(self, static_image_mode: bool = True, min_confidence: float = 0.0) -> None:
        self.static_image_mode = bool(static_image_mode)
        self.min_confidence = float(min_confidence)
        self._detectors: dict[str, BlazePoseDetector] = {}
        self.last: tuple[np.ndarray, np.ndarray] | None = None
        _import_pose_solution()  # fail at construction, not on the first frame

    def __call__(self, images, grids, sigma: float) -> np.ndarray:
        """Heatmaps (V, 17, h, w) of one synchronized set; see the class docstring."""
        if len(images) != len(grids):
            raise MvposeError(f"BlazePose source: {len(images)} images for {len(grids)} heatmap cameras")
        sizes = {(g.width, g.height) for g in grids}
        if len(sizes) != 1:
            raise MvposeError(f"heatmap cameras must share one grid size, got {sorted(sizes)}")
        grid = sizes.pop()
        points, conf, maps = [], [], []
        for image, camera in zip(images, grids):
            detector = self._detectors.get(camera.name)
            if detector is None:
                detector = self._detectors[camera.name] = BlazePoseDetector(self.static_image_mode)
            det = detector.detect(image)
            amp = np.where(det.confidence >= self.min_confidence, det.confidence, 0.0)
            points.append(det.keypoints)
            conf.append(det.confidence)
            maps.append(keypoints_to_heatmaps(det.keypoints, amp, (image.shape[1], image.shape[0]), grid, sigma))
        self.last = (np.stack(points), np.stack(conf))
        return np.stack(maps)

    def close(self) -> None:
        """Release every detector."""
        for detector in self._detectors.values():
            detector.close()
        self._detectors.clear()


def iter_video_frames(paths: Iterable, rgb: bool = True) -> Iterator[list[np.ndarray]]:
    """Synchronized frames of several video files (cv2), as lists of RGB images, until one file ends."""
    import cv2

    paths = list(paths)
    captures = [cv2.VideoCapture(str(p)) for p in paths]
    try:
        for p, cap in zip(paths, captures):
            if not cap.isOpened():
                raise MvposeError(f"cannot open video '{p}'")
        while True:
            images = []
            for cap in captures:
                ok, bgr = cap.read()
                if not ok:
                    return
                images.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if rgb else bgr)
            yield images
    finally:
        for cap in captures:
            cap.release()
