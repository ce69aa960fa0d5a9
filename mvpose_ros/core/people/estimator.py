"""Several people per set, end to end: association, per-person 3D, tracking, temporal filter.

The 3D people stage of the graph (people_node) in pure Python. Per set it takes every view's 2D
people (keypoints in image pixels with confidences, any order, no identities):

1. ``associate`` groups them into persons across views (a detection that fits nobody is left out)
   and triangulates each from its views;
2. ``Tracker`` gives those poses stable ids (-1 while tentative);
3. each person's 3D pose comes from the views that saw them only: ``triangulation`` keeps the
   association's confidence-weighted triangulation; ``psm`` / ``rpsm`` render that person's
   keypoints as Gaussian heatmaps (amplitude = confidence) on each such view's heatmap grid and run
   the 3D stage (``core.pose3d.estimate_pose_std``), so another person in the same image never
   enters its unary; a confirmed id keeps its own ``LimbTracker`` (that person's limb lengths,
   online; it lowered the error of both people of ``bench_people_graph``'s scene by about 1 mm);
4. ``PeopleFilter`` smooths confirmed people per joint (causal) and gives each joint's std (m). The
   3D stage's own per-joint std (``pose3d.uncertainty``, psm / rpsm; NaN from triangulation) goes
   with each pose; the filter weights by it with ``people_filter.measurement_noise: solver`` and
   ignores it with ``fixed`` (``core.people.filtering``; bench/bench_people_filter.py's ``solver``
   part compares the two).

A stamp earlier than the last one (a bag played again, a restarted source) starts tracker and
filter afresh; ``restarts`` counts it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mvpose_ros.core.detectors.blazepose import keypoints_to_heatmaps
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.heatmaps.grid import heatmap_camera
from mvpose_ros.core.people.association import Person, associate
from mvpose_ros.core.people.filtering import FilterConfig, PeopleFilter
from mvpose_ros.core.people.tracking import Tracker, TrackerConfig
from mvpose_ros.core.pose3d.estimate import POSE_METHODS, estimate_pose_std
from mvpose_ros.core.pose3d.limb_online import LimbTracker
from mvpose_ros.core.pose3d.pictorial import RpsmConfig
from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = ["PeopleSet", "PeopleEstimator", "person_heatmaps"]


@dataclass(frozen=True)
class PeopleSet:
    """One set's people: ids (P,) (-1 tentative), joints (P, J, 3) m (filtered once confirmed), std (P, J) m
    (NaN unknown), confidence (P, J) in [0, 1], views (P, V) bool (which views saw each), ``longest``:
    index of the longest-tracked confirmed person (-1: none), detections (P, V) int: the index in view v's
    detections of the one each person took (-1: none; the association's ``Person.views``).
    """

    ids: np.ndarray
    joints: np.ndarray
    std: np.ndarray
    confidence: np.ndarray
    views: np.ndarray
    longest: int
    detections: np.ndarray | None = None

    @property
    def confirmed(self) -> np.ndarray:
        """Indices of the people with a public id."""
        return np.flatnonzero(self.ids >= 0)


def person_heatmaps(person: Person, points: Sequence[np.ndarray], confidences: Sequence[np.ndarray],
                    rig: CameraRig, grid_size: tuple[int, int], sigma: float, min_confidence: float
                    ) -> tuple[np.ndarray, list]:
    """(V', J, h, w) Gaussian maps of one person's keypoints in the V' views that saw them, and those views'
    grid cameras (``heatmap_camera``); joints under ``min_confidence`` get empty maps.
    """
    views = [v for v, i in enumerate(person.views) if i >= 0]
    maps, grids = [], []
    for v in views:
        cam = rig[v]
        conf = np.asarray(confidences[v][person.views[v]], dtype=np.float64)
        amp = np.where(conf >= min_confidence, conf, 0.0)
        maps.append(keypoints_to_heatmaps(points[v][person.views[v]], amp, (cam.width, cam.height), grid_size, sigma))
        grids.append(heatmap_camera(cam, *grid_size))
    return np.stack(maps), grids


class PeopleEstimator:
    """Per set: 2D people of every view -> ``PeopleSet`` (module docstring).

    method : one of ``POSE_METHODS``; threshold_px, min_views, min_confidence : ``associate``'s (the
    threshold is in image pixels: about 25 px suits 1000 px images, scale it with the image size);
    grid_size (w, h) and sigma (grid px) : the rendered maps of ``psm`` / ``rpsm``.
    """

    def __init__(self, method: str = "triangulation", tracker: TrackerConfig | None = None,
                 people_filter: FilterConfig | None = None, rpsm: RpsmConfig | None = None, priors: object = None,
                 threshold_px: float = 25.0, min_views: int = 2, min_confidence: float = 0.3,
                 grid_size: tuple[int, int] = (64, 64), sigma: float = 2.0, skeleton: Skeleton = H36M17) -> None:
        if method not in POSE_METHODS:
            raise MvposeError(f"parameter 'method' must be one of {list(POSE_METHODS)}, got '{method}'")
        if method != "triangulation" and priors is None:
            raise MvposeError(f"method '{method}' needs limb-length priors")
        self.method, self.rpsm, self.priors, self.skeleton = method, rpsm or RpsmConfig(), priors, skeleton
        self.threshold_px, self.min_views = float(threshold_px), int(min_views)
        self.min_confidence = float(min_confidence)
        self.grid_size, self.sigma = (int(grid_size[0]), int(grid_size[1])), float(sigma)
        self.tracker_config = tracker or TrackerConfig()
        self.filter_config = people_filter or FilterConfig()
        self.restarts = 0
        self.reset()

    def reset(self) -> None:
        """Forget every track and filter (new ids from 0)."""
        self.tracker = Tracker(self.tracker_config)
        self.limbs: dict[int, LimbTracker] = {}
        self._last_stamp = -np.inf
        self.filter = PeopleFilter(self.skeleton.num_joints, self.filter_config, self.skeleton.parents)

    def _pose(self, person: Person, track: int, points, confidences, rig: CameraRig) -> tuple[np.ndarray, ...]:
        """(J, 3) joints, (J,) confidence and (J,) std (m, NaN unknown) of one associated person (``track``:
        its id, -1 tentative).
        """
        if self.method == "triangulation":
            conf = np.stack([np.nan_to_num(confidences[v][i]) for v, i in enumerate(person.views) if i >= 0])
            return (person.joints, np.where(np.isfinite(person.joints).all(-1), conf.mean(axis=0), 0.0),
                    np.full(len(person.joints), np.nan))
        maps, grids = person_heatmaps(person, points, confidences, rig, self.grid_size, self.sigma,
                                      self.min_confidence)
        if track >= 0 and track not in self.limbs:
            self.limbs[track] = LimbTracker(self.priors, self.skeleton)
        limbs = self.limbs.get(track) if track >= 0 else None
        found = estimate_pose_std(maps, grids, self.method, self.rpsm, self.priors, self.skeleton, tracker=limbs)
        return found.joints, found.confidence, found.std

    def __call__(self, stamp_s: float, points: Sequence[np.ndarray], confidences: Sequence[np.ndarray],
                 rig: CameraRig) -> PeopleSet:
        """The people of one set: ``points[v]`` (P_v, J, 2) image px and ``confidences[v]`` (P_v, J) of view v
        of ``rig`` (image cameras). Raises MvposeError on bad shapes.
        """
        J = self.skeleton.num_joints
        persons = associate(points, confidences, rig, self.threshold_px, self.min_views, self.min_confidence)
        if stamp_s < self._last_stamp:  # back in time: a new run of the same scene
            self.restarts += 1
            self.reset()
        ids = self.tracker.update(stamp_s, np.stack([p.joints for p in persons]) if persons else np.zeros((0, J, 3)))
        self._last_stamp = float(stamp_s)
        poses = [self._pose(p, int(i), points, confidences, rig) for p, i in zip(persons, ids)]
        joints = np.stack([j for j, _, _ in poses]) if poses else np.zeros((0, J, 3))
        confidence = np.stack([c for _, c, _ in poses]).astype(np.float64) if poses else np.zeros((0, J))
        solver_std = np.stack([s for _, _, s in poses]).astype(np.float64) if poses else np.zeros((0, J))
        filtered, std = self.filter.update(stamp_s, ids, joints, solver_std)
        self.limbs = {k: v for k, v in self.limbs.items() if k in self.filter.ids}  # forgotten people
        longest = np.flatnonzero((ids == self.tracker.longest()) & (ids >= 0))
        taken = np.array([p.views for p in persons], dtype=int).reshape(len(persons), len(rig))
        return PeopleSet(np.asarray(ids, dtype=int), filtered, std, confidence, taken >= 0,
                         int(longest[0]) if len(longest) else -1, taken)
