"""Person crops for the network source, placed without ground truth: BlazePose's person detector, or the
pose tracked over the previous sets.

The shipped model was trained on square person crops (``core.fusion.inputs.person_boxes``: 1.25 x the
joints' extent); on whole images the person is too small for it. ``CropNetwork`` crops each view around
a box, runs the network (``heatmap_sources.NetworkSource``, its fusion layer given the crops' heatmap
cameras) and resamples the (J, h, w) crop heatmaps onto the fixed whole-image grid (``grid_camera``),
zero outside the crop, so the 3D stage works as with any other source. Where the boxes come from:

- ``DetectorBoxes``: BlazePose's person detector (``core.detectors.pose_detector``, LiteRT) on each view,
  the best-scoring person's crop (centred on the hip centre, as BlazePose crops for its landmark model);
  a view with no detection keeps its last box, or the whole image.
- ``TrackedBoxes``: the detector's boxes moved with the previous set's 3D pose, projected into each view;
  the set's own crop heatmaps, triangulated robustly (``triangulate_robust``), give the next pose. The
  detector runs on the first set, every ``redetect_every`` sets, and when the pose is lost (too few
  joints agree across views).
- ``GroundTruthBoxes`` (evaluation only, ``stages.evaluation_stage``): the paper's H36M protocol.

Boxes are snapped to a grid (side to steps of 2^(1/16), centre to ``box_step`` heatmap pixels of that
side) so that a still person, or a view whose crop barely moves, repeats its crop cameras exactly and
the fusion layer's epipolar operators come from its cache (``core.fusion.operator_cache``).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from mvpose_ros.core.fusion.inputs import CropSpec
from mvpose_ros.core.fusion.operator_cache import camera_geometry_key
from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.geometry.triangulation import triangulate_robust
from mvpose_ros.core.heatmaps.grid import heatmap_camera
from mvpose_ros.core.heatmaps.maps import apply_affine, argmax_subpixel, compose_affine, invert_affine, resize_affine
from mvpose_ros.errors import MvposeError
from mvpose_ros.stages.source_choices import NETWORK_CROPS

__all__ = ["NETWORK_CROPS", "snap_boxes", "whole_image_box", "DetectorBoxes", "TrackedBoxes", "CropNetwork"]

_SIDE_STEPS = 16  # box sides snap to 2 ** (k / 16): 4.4 % apart


def snap_boxes(centres: np.ndarray, sides: np.ndarray, heatmap_side: int, step: float) -> tuple:
    """Boxes on a grid: sides to powers of 2^(1/16), centres to ``step`` heatmap pixels of the snapped side.

    centres (V, 2), sides (V,) image px -> the same, snapped; ``step`` 0 leaves them as they are.
    """
    centres, sides = np.asarray(centres, dtype=np.float64), np.asarray(sides, dtype=np.float64)
    if step <= 0:
        return centres, sides
    sides = 2.0 ** (np.round(np.log2(sides) * _SIDE_STEPS) / _SIDE_STEPS)
    cell = (sides * step / heatmap_side)[:, None]
    return np.round(centres / cell) * cell, sides


def whole_image_box(camera: Camera) -> tuple[np.ndarray, float]:
    """(centre (2,), side) of the square that holds the whole image."""
    return np.array([(camera.width - 1) / 2.0, (camera.height - 1) / 2.0]), float(max(camera.width, camera.height))


class DetectorBoxes:
    """One square box per view from BlazePose's person detector (see the module docstring).

    scale multiplies the detector's crop side (2.5 x the hip-to-scale-point distance). Raises MvposeError
    naming the option when the detector cannot load (the LiteRT runtime or its model missing).
    """

    def __init__(self, min_score: float = 0.5, scale: float = 1.0) -> None:
        if not scale > 0:
            raise MvposeError(f"detector crops: scale must be positive, got {scale!r}")
        try:
            from mvpose_ros.core.detectors.pose_detector import PersonDetector

            self.detector = PersonDetector(min_score=min_score, max_people=1)
        except (MvposeError, ImportError) as exc:
            raise MvposeError(f"crop 'detector' needs BlazePose's person detector (ai-edge-litert and the "
                              f"mediapipe model): {exc}") from exc
        self.scale = float(scale)
        self._last: dict[str, tuple[np.ndarray, float]] = {}
        self.detected = self.missed = 0

    def view_box(self, camera: Camera, image: np.ndarray) -> tuple[np.ndarray, float]:
        """(centre, side) of one view: the best detection, else the view's last box, else the whole image."""
        found = self.detector.detect(np.asarray(image))
        if found:
            roi = found[0].roi()
            self.detected += 1
            self._last[camera.name] = (np.asarray(roi.centre, dtype=np.float64), float(roi.size) * self.scale)
        else:
            self.missed += 1
        return self._last.get(camera.name) or whole_image_box(camera)

    def __call__(self, cameras: Sequence[Camera], images: Sequence[np.ndarray], ground_truth=None) -> tuple:
        """(centres (V, 2), sides (V,)) image px for the views' RGB ``images``."""
        boxes = [self.view_box(c, im) for c, im in zip(cameras, images)]
        return np.stack([b[0] for b in boxes]), np.array([b[1] for b in boxes])

    def observe(self, cameras: Sequence[Camera], uv: np.ndarray, confidence: np.ndarray) -> None:
        """Nothing to learn from the set's heatmaps (each set is detected afresh)."""

    def counts(self) -> dict:
        """Views the detector found a person in, and views it did not (those keep their last box)."""
        return {"crop_views_detected": self.detected, "crop_views_missed": self.missed}


class TrackedBoxes:
    """Boxes that follow the person's tracked 3D pose between detections (see the module docstring).

    A detected set's boxes are tied to the pose triangulated from its own crop heatmaps: per view, the box
    centre's offset from the projected anchor (the pelvis, else the median of the joints) and its side,
    both scaled by the anchor's depth. Later sets move each box with the anchor of the previous set's
    pose. Tying the box to one joint, not to the extent of the joints found, matters: joints hidden by an
    occluder drop out of the triangulation, and a box around the rest would cut them off and stay cut.
    The pose keeps joints the views agree on (robust triangulation, inliers within ``threshold`` x the
    median box side, within ``body_radius`` metres of the joints' median); with fewer than ``min_joints``
    the next set is detected again, as is every ``redetect_every``-th set (0: only when lost), so a box
    follows changes of posture. ``detector`` places the boxes of detected sets.
    """

    def __init__(self, detector: DetectorBoxes, min_joints: int = 8, threshold: float = 0.08,
                 body_radius: float = 1.1, redetect_every: int = 10) -> None:
        self.detector, self.min_joints = detector, int(min_joints)
        self.threshold, self.body_radius = float(threshold), float(body_radius)
        self.redetect_every = int(redetect_every)
        self.pose: np.ndarray | None = None  # (J, 3) world metres of the last set, NaN where no views agreed
        self._anchor: tuple | None = None  # (offsets (V, 2) px per metre of depth, sides x depth (V,))
        self._boxes: tuple | None = None  # (centres, sides) of the last set
        self._detected_now = False
        self._since_detection = 0
        self.tracked = self.detected = 0

    def counts(self) -> dict:
        """Sets whose boxes followed the tracked pose, sets the detector placed, and the detector's view counts."""
        return {"crop_sets_tracked": self.tracked, "crop_sets_detected": self.detected} | self.detector.counts()

    @staticmethod
    def _anchor_point(pose: np.ndarray) -> np.ndarray:
        finite = np.isfinite(pose).all(-1)
        return pose[0] if finite[0] else np.median(pose[finite], axis=0)

    def __call__(self, cameras: Sequence[Camera], images: Sequence[np.ndarray], ground_truth=None) -> tuple:
        """(centres (V, 2), sides (V,)) image px: boxes moved with the tracked pose, or the detector's."""
        due = self.redetect_every > 0 and self._since_detection >= self.redetect_every
        self._detected_now = self.pose is None or self._anchor is None or due
        if not self._detected_now:
            anchor = self._anchor_point(self.pose)
            uv, depth = zip(*(c.project(anchor[None], return_depth=True) for c in cameras))
            uv, depth = np.concatenate(uv), np.concatenate(depth)
            if np.isfinite(uv).all() and np.all(depth > 0):
                offsets, sides = self._anchor
                self.tracked += 1
                self._since_detection += 1
                self._boxes = (uv + offsets / depth[:, None], sides / depth)
                return self._boxes
            self._detected_now = True
        self.detected += 1
        self._since_detection = 0
        self._boxes = self.detector(cameras, images)
        return self._boxes

    def observe(self, cameras: Sequence[Camera], uv: np.ndarray, confidence: np.ndarray) -> None:
        """The set's joints: (V, J, 2) image px peaks of its crop heatmaps and (V, J) peak values -> next pose."""
        weight = np.where(np.isfinite(uv).all(-1), np.clip(confidence, 0.0, None), 0.0)
        threshold = self.threshold * float(np.median(self._boxes[1])) if self._boxes is not None else 20.0
        points, inliers = triangulate_robust(np.where(weight[..., None] > 0, uv, np.nan), CameraRig(tuple(cameras)),
                                             weight, threshold_px=max(threshold, 1.0))
        agreed = np.isfinite(points).all(-1) & (inliers.sum(0) >= 2)
        if agreed.any():
            centre = np.median(points[agreed], axis=0)
            agreed &= np.linalg.norm(np.where(agreed[:, None], points, centre) - centre, axis=-1) <= self.body_radius
        self.pose = np.where(agreed[:, None], points, np.nan) if agreed.sum() >= self.min_joints else None
        if self.pose is None:
            self._anchor = None
        elif self._detected_now and self._boxes is not None:  # tie the detected boxes to this pose's anchor
            anchor = self._anchor_point(self.pose)
            proj, depth = zip(*(c.project(anchor[None], return_depth=True) for c in cameras))
            proj, depth = np.concatenate(proj), np.concatenate(depth)
            centres, sides = self._boxes
            ok = np.isfinite(proj).all() and np.all(depth > 0)
            self._anchor = ((centres - proj) * depth[:, None], sides * depth) if ok else None


class CropNetwork:
    """The network on square person crops, its heatmaps resampled onto whole-image grids (module docstring).

    network: a ``NetworkSource`` (its ``fusion`` mode applies on the crops' heatmap cameras); heatmap_size
    (w, h) of the whole-image grids; boxes: ``DetectorBoxes`` / ``TrackedBoxes`` / ground-truth boxes, called
    ``boxes(cameras, images, ground_truth)``, told each set's peaks by ``observe``; box_step: the snapping
    grid in heatmap px (0: exact boxes). ``boxes_used`` keeps the last set's (centres, sides).
    """

    def __init__(self, network, heatmap_size: tuple[int, int], boxes, box_step: float = 1.0) -> None:
        self.network, self.boxes, self.box_step = network, boxes, float(box_step)
        self.heatmap_size = (int(heatmap_size[0]), int(heatmap_size[1]))
        self.spec = CropSpec(input_size=network.input_size[0], heatmap_size=network.heatmap_size[0])
        self._cameras: dict[tuple, Camera] = {}
        self.boxes_used: tuple | None = None

    def grid_camera(self, camera: Camera) -> Camera:
        """The whole-image heatmap grid of an image camera (remembered, to find the image camera again)."""
        grid = heatmap_camera(camera, *self.heatmap_size)
        self._cameras[camera_geometry_key(grid)] = camera
        return grid

    def _image_cameras(self, grids: Sequence[Camera]) -> list[Camera]:
        try:
            return [self._cameras[camera_geometry_key(g)] for g in grids]
        except KeyError as exc:
            raise MvposeError("network crops: a heatmap grid that grid_camera did not make") from exc

    def __call__(self, grids: Sequence[Camera], images: Sequence[np.ndarray] | None = None,
                 ground_truth: np.ndarray | None = None, stamp_ns: int = 0) -> np.ndarray:
        """(V, J, h, w) float32 heatmaps on ``grids`` from the crops of RGB ``images``."""
        if images is None or len(images) != len(grids):
            raise MvposeError(f"network crops: the set at stamp {stamp_ns} ns needs one image per view")
        cameras = self._image_cameras(grids)
        centres, sides = self.boxes(cameras, images, ground_truth)
        centres, sides = snap_boxes(centres, sides, self.spec.heatmap_size, self.box_step)
        self.boxes_used = (centres, sides)
        side, hw = self.spec.input_size, self.spec.heatmap_size
        to_crop, to_heatmap = self.spec.affines(centres, sides)
        crops = np.stack([cv2.warpAffine(np.asarray(im), A, (side, side), flags=cv2.INTER_LINEAR,
                                         borderMode=cv2.BORDER_CONSTANT) for im, A in zip(images, to_crop)])
        crop_grids = [c.with_affine(A, hw, hw) for c, A in zip(cameras, to_heatmap)]
        maps = self.network.heatmaps(crops, crop_grids, to_heatmap)  # (V, J, hw, hw)
        uv, peak = argmax_subpixel(maps)
        self.boxes.observe(cameras, apply_affine(invert_affine(to_heatmap), uv), peak)
        return self._to_grids(maps, cameras, grids, to_heatmap)

    @staticmethod
    def _to_grids(maps: np.ndarray, cameras: Sequence[Camera], grids: Sequence[Camera],
                  to_heatmap: np.ndarray) -> np.ndarray:
        """Crop heatmaps (V, J, hw, hw) -> whole-image grids (V, J, h, w), zero outside each crop."""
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
        """Nothing to release (the detector's LiteRT interpreter goes with the object)."""
