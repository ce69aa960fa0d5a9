"""The 2D stage of the people graph: each view's people as keypoints + confidences, no identities.

``keypoints``: everyone's ground truth (``/humans_3d/ground_truth``, taken at each camera's capture
time) projected into each view as a detector would report it (``simulated_detections``: order
shuffled per view, optional pixel noise, missed joints, spurious people), drawn from a generator
seeded by (seed, stamp, view) so a run repeats exactly; it tests association, tracking and the 3D
stage without a detector. ``blazepose_multi``: BlazePose's own detector and landmark models run
directly on each image (``core.detectors.multi_person``), one tracker per camera; a stamp before the
previous one (a bag played again) resets the trackers.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.heatmaps.grid import heatmap_camera
from mvpose_ros.core.people.simulated_detections import view_detections
from mvpose_ros.errors import MvposeError

__all__ = ["PEOPLE_SOURCES", "PeopleSource"]

#: Values of people_2d_node's ``source`` parameter.
PEOPLE_SOURCES = ("keypoints", "blazepose_multi")
#: The multi-person source also renders heatmaps; the keypoint path needs none, so they go on a tiny grid.
_UNUSED_GRID = 4


class PeopleSource:
    """One set's views -> per view (keypoints (P_v, J, 2) image px, confidences (P_v, J)); see the module docstring.

    noise_px, missed_joint, spurious, seed : ``keypoints`` only (``view_detections``); detector : keyword
    arguments of ``MultiPersonPose`` for ``blazepose_multi``. Raises MvposeError naming the parameter for an
    unknown source or a detector parameter out of range.
    """

    def __init__(self, source: str, noise_px: float = 0.0, missed_joint: float = 0.0, spurious: float = 0.0,
                 seed: int = 0, detector: dict | None = None) -> None:
        if source not in PEOPLE_SOURCES:
            raise MvposeError(f"parameter 'source' must be one of {list(PEOPLE_SOURCES)}, got '{source}'")
        self.source, self.noise_px, self.missed_joint, self.spurious = source, noise_px, missed_joint, spurious
        self.seed = int(seed)
        self.detector = None
        self._last_stamp = -1
        if source == "blazepose_multi":
            from mvpose_ros.core.detectors.multi_person import MultiPersonHeatmapSource

            self.detector = MultiPersonHeatmapSource(mode="gaussian", **(detector or {}))

    @property
    def needs_images(self) -> bool:
        """Whether a set must carry its images (the keypoint source needs none)."""
        return self.detector is not None

    def __call__(self, cameras: Sequence[Camera], images: Sequence[np.ndarray] | None = None,
                 people: Sequence[np.ndarray] | None = None, stamp_ns: int = 0
                 ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Every view's people: from RGB ``images`` (H, W, 3) uint8, or from ``people[v]`` (P, J, 3) world
        metres at view v's capture time; ``cameras`` are the image cameras (world poses set).
        """
        if self.detector is None:
            return [self._simulated(cam, view_people, stamp_ns, v)
                    for v, (cam, view_people) in enumerate(zip(cameras, people))]
        if stamp_ns < self._last_stamp:
            for tracker in self.detector.trackers.values():
                tracker.reset()
        self._last_stamp = stamp_ns
        if len(images) != len(cameras):
            raise MvposeError(f"people source: {len(images)} images for {len(cameras)} cameras")
        out = []
        for image, cam in zip(images, cameras):
            found = self.detector.view(image, heatmap_camera(cam, _UNUSED_GRID, _UNUSED_GRID), 1.0)
            out.append((found.keypoints, found.confidence))
        return out

    def _simulated(self, camera: Camera, people: np.ndarray, stamp_ns: int, view: int) -> tuple[np.ndarray, ...]:
        rng = np.random.default_rng([self.seed, int(stamp_ns), view])
        found = view_detections(CameraRig((camera,)), people, rng, self.noise_px, self.missed_joint,
                                spurious=self.spurious)
        return found.points[0], found.confidences[0]

    def close(self) -> None:
        """Drop the detector's interpreters."""
        self.detector = None
