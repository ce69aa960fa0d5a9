"""Several people per camera from BlazePose's own models: detect, crop, track, and heatmaps for the 3D stage.

``MultiPersonPose`` keeps one camera's people from frame to frame as BlazePose's graph does for one:
each tracked person's crop is made from their previous frame's auxiliary landmarks (hip centre and
scale point), so the landmark model runs on it without the detector. The detector runs when needed:
on the first frame, when nobody is tracked, when a track is lost (pose score below ``min_pose_score``)
in this frame, and every ``detect_every`` frames to find people who entered. A detection whose hip
centre and scale point lie near a tracked person's is that person (no landmark run); a new person's
landmarks that duplicate a tracked one's (two crops converged on one body) are dropped, keeping the
older track. People too small for the detector on the whole frame (under about a quarter of its height)
are searched for in square tiles of the frame (``tile_every``: one tile every that many frames, in turn,
so a sweep costs one detector run per tile spread over frames; tiles mostly inside a tracked person's
body are skipped). A sweep that found nobody new doubles the frames between tiles, up to ``tile_backoff``
times ``tile_every``; a new person or a lost track brings it back to ``tile_every`` (on the shared clip the
bystander is found in the first sweep, after which the tiles found nobody: with ``tile_backoff`` 4 the
tile runs per frame fall from 1/2 to 1/8 once everyone is found). Track ids are per camera, stable while
a person stays tracked; matching people across cameras and over gaps is the association's and the 3D
tracker's job.

``MultiPersonHeatmapSource`` is the graph's 2D stage for several people: per view, per person, the
landmark model's own heatmaps resampled onto the view's heatmap grid (``pose_landmarks.grid_heatmaps``,
the grid cameras of ``core.heatmaps.grid.heatmap_camera``) or Gaussians at the keypoints as the legacy
source draws them, with the H36M17 keypoints for association.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mvpose_ros.core.detectors.blazepose import keypoints_to_heatmaps
from mvpose_ros.core.detectors.pose_detector import PersonDetection, PersonDetector, check_rgb, square_tiles
from mvpose_ros.core.detectors.pose_landmarks import (
    AUX_HIP,
    AUX_SCALE,
    NUM_BODY,
    LandmarkModel,
    PersonLandmarks,
    grid_heatmaps,
)
from mvpose_ros.errors import MvposeError

__all__ = ["HEATMAP_MODES", "MultiPersonHeatmapSource", "MultiPersonPose", "TrackedPerson", "ViewPeople"]

#: ``MultiPersonHeatmapSource`` maps: the landmark model's heatmaps, or Gaussians at the keypoints.
HEATMAP_MODES = ("model", "gaussian")
#: A detection is a tracked person when both its keypoints lie within this fraction of the person's
#: hip-to-scale-point distance from the person's auxiliary landmarks.
_SAME_PERSON_KEYPOINTS = 0.3
#: Two people's body landmarks closer than this fraction of the larger body (median over visible
#: landmarks) are one person seen through two crops.
_DUPLICATE_LANDMARKS = 0.1
#: A new person whose body box lies this much (share of its area) inside a tracked person's box is a
#: part of that person fitted as a whole body (seen on the shared clip with tiles: legs, a forearm).
_CONTAINED = 0.7
#: A tile of the small-people search whose area lies this much inside a tracked person's body box is skipped.
_TILE_COVERED = 0.5


@dataclass
class TrackedPerson:
    """One person of one camera: a per-camera id, the latest landmarks, frames tracked, found by the detector now."""

    track_id: int
    landmarks: PersonLandmarks
    frames: int = 1
    detected: bool = False


@dataclass
class _Counters:
    frames: int = 0
    detector_runs: int = 0
    tile_runs: int = 0
    landmark_runs: int = 0
    tracks_lost: int = 0
    duplicates_dropped: int = 0
    too_small: int = 0
    tiles_skipped: int = 0


def _same_person(detection: PersonDetection, person: PersonLandmarks) -> bool:
    """Whether a detection's hip centre and scale point lie on a tracked person's auxiliary landmarks."""
    aux = person.landmarks[[AUX_HIP, AUX_SCALE]]
    reach = np.hypot(*(aux[1] - aux[0])) * _SAME_PERSON_KEYPOINTS
    return bool(np.all(np.linalg.norm(detection.keypoints[:2] - aux, axis=1) < reach))


def _inside(inner: PersonLandmarks, outer: PersonLandmarks) -> bool:
    """Whether most of ``inner``'s body box lies inside ``outer``'s."""
    a, b = inner.body_box(), outer.body_box()
    overlap = np.prod(np.clip(np.minimum(a[2:], b[2:]) - np.maximum(a[:2], b[:2]), 0.0, None))
    return bool(overlap > _CONTAINED * max(np.prod(a[2:] - a[:2]), 1.0))


def _duplicates(a: PersonLandmarks, b: PersonLandmarks, min_visibility: float = 0.5) -> bool:
    """Whether two landmark sets are one body (median distance of mutually visible landmarks is small)."""
    visible = (a.visibility[:NUM_BODY] >= min_visibility) & (b.visibility[:NUM_BODY] >= min_visibility)
    if visible.sum() < 3:
        visible = np.ones(NUM_BODY, dtype=bool)
    distance = np.median(np.linalg.norm(a.landmarks[:NUM_BODY][visible] - b.landmarks[:NUM_BODY][visible], axis=1))
    size = max(np.ptp(a.body_box().reshape(2, 2), axis=0).max(), np.ptp(b.body_box().reshape(2, 2), axis=0).max())
    return bool(distance < _DUPLICATE_LANDMARKS * max(size, 1.0))


class MultiPersonPose:
    """One camera's people, tracked between frames; see the module docstring. Call with one RGB image per frame.

    detect_every : frames between detector runs while everyone is tracked (1: every frame); max_people :
    people kept per image; min_detection_score : detector threshold; min_pose_score : landmark-model pose
    score below which a crop holds nobody (track lost, or a detection rejected); track : False makes every
    frame independent (detector and crops from its detections every frame, new ids each frame: BlazePose's
    static image mode); tile_every : search one tile of the frame every this many frames (0: never);
    tile_backoff : the frames between tiles double after each sweep that found nobody new, up to this many
    times ``tile_every`` (1: always ``tile_every``); tile_fraction : a tile's side over the frame's short
    side; min_height : a new person's visible body
    must be at least this share of the image height (smaller finds on the shared clip were objects);
    num_threads : LiteRT's.
    ``counters`` counts frames, detector and landmark runs, lost tracks and dropped duplicates.
    """

    def __init__(self, detect_every: int = 10, max_people: int = 6, min_detection_score: float = 0.5,
                 min_pose_score: float = 0.5, track: bool = True, tile_every: int = 0, tile_fraction: float = 0.5,
                 min_height: float = 0.1, num_threads: int = 1, tile_backoff: int = 1,
                 detector: PersonDetector | None = None,
                 landmark_model: LandmarkModel | None = None) -> None:
        for name, value, ok in (("detect_every", detect_every, int(detect_every) >= 1),
                                ("max_people", max_people, int(max_people) >= 1),
                                ("tile_every", tile_every, int(tile_every) >= 0),
                                ("tile_backoff", tile_backoff, int(tile_backoff) >= 1),
                                ("min_pose_score", min_pose_score, 0.0 <= float(min_pose_score) <= 1.0),
                                ("tile_fraction", tile_fraction, 0.0 < float(tile_fraction) <= 1.0),
                                ("min_height", min_height, 0.0 <= float(min_height) < 1.0)):
            if not ok:
                raise MvposeError(f"multi-person parameter '{name}' is out of range: {value!r}")
        self.detect_every, self.max_people, self.tile_every = int(detect_every), int(max_people), int(tile_every)
        self.min_pose_score, self.track = float(min_pose_score), bool(track)
        self.tile_fraction, self.min_height = float(tile_fraction), float(min_height)
        self.detector = detector or PersonDetector(min_detection_score, max_people=max(10, self.max_people),
                                                   num_threads=num_threads)
        self.landmark_model = landmark_model or LandmarkModel(num_threads=num_threads)
        self.people: list[TrackedPerson] = []
        self.counters = _Counters()
        self._next_id = 0
        self._since_detection = 0
        self._tile_index = 0
        self.tile_backoff = int(tile_backoff)
        #: frames between tiles now: ``tile_every``, doubled after each sweep that found nobody new.
        self.tile_interval = self.tile_every
        self._sweep_found = False

    def reset(self) -> None:
        """Forget every track (e.g. after a jump in the stream); ids keep counting up."""
        self.people = []
        self._since_detection = 0
        self.tile_interval = self.tile_every

    def _landmarks(self, image: np.ndarray, roi) -> PersonLandmarks | None:
        self.counters.landmark_runs += 1
        found = self.landmark_model.run(image, roi)
        return found if found.pose_score >= self.min_pose_score else None

    def _track(self, image: np.ndarray) -> tuple[list[TrackedPerson], list[TrackedPerson]]:
        """Follow every track into this frame; returns the survivors and the lost ones."""
        kept: list[TrackedPerson] = []
        lost: list[TrackedPerson] = []
        for person in self.people:
            try:
                found = self._landmarks(image, person.landmarks.next_roi())
            except MvposeError:  # a degenerate crop (the scale point collapsed onto the hips)
                found = None
            if found is None:
                lost.append(person)
                self.counters.tracks_lost += 1
                continue
            if any(_duplicates(found, other.landmarks) for other in kept):
                self.counters.duplicates_dropped += 1
                continue
            kept.append(TrackedPerson(person.track_id, found, person.frames + 1))
        return kept, lost

    def _new_person(self, found: PersonLandmarks, people: list[TrackedPerson], image_height: int) -> bool:
        """Whether a detection's landmarks are a person nobody tracks and tall enough to keep."""
        if np.ptp(found.body_box()[[1, 3]]) < self.min_height * image_height:
            self.counters.too_small += 1
            return False
        if any(_duplicates(found, p.landmarks) or _inside(found, p.landmarks) for p in people):
            self.counters.duplicates_dropped += 1
            return False
        return True

    def _add_detected(self, image: np.ndarray, people: list[TrackedPerson], lost: list[TrackedPerson],
                      tile: tuple[int, int, int] | None = None) -> None:
        """Run the detector (on the frame, or one tile) and start a track for each new person it finds.

        A person found where a track was lost in this frame takes that track's id back.
        """
        if tile is None:
            self.counters.detector_runs += 1
            self._since_detection = 0
        else:
            self.counters.tile_runs += 1
        for detection in self.detector.detect(image, tile):
            if len(people) >= self.max_people:
                break
            if any(_same_person(detection, p.landmarks) for p in people):
                continue
            try:
                found = self._landmarks(image, detection.roi())
            except MvposeError:
                continue
            if found is None or not self._new_person(found, people, image.shape[0]):
                continue
            back = next((p for p in lost if _duplicates(found, p.landmarks)), None)
            if back is not None:
                lost.remove(back)
                people.append(TrackedPerson(back.track_id, found, back.frames + 1, detected=True))
            else:
                people.append(TrackedPerson(self._next_id, found, 1, detected=True))
                self._next_id += 1

    def _next_tile(self, tiles: list[tuple[int, int, int]], people: list[TrackedPerson]) -> tuple[int, int, int] | None:
        """The sweep's next tile that is not mostly covered by a tracked person (None: every tile is).

        A tile inside a tracked body would find that body again; skipping it shortens the sweep, so a
        small newcomer is found sooner for the same number of detector runs.
        """
        boxes = np.array([p.landmarks.body_box() for p in people]).reshape(-1, 4)
        for _ in range(len(tiles)):
            x0, y0, side = tiles[self._tile_index % len(tiles)]
            self._tile_index += 1
            lo = np.maximum(boxes[:, :2], (x0, y0))
            hi = np.minimum(boxes[:, 2:], (x0 + side, y0 + side))
            if not np.any(np.prod(np.clip(hi - lo, 0.0, None), axis=1) > _TILE_COVERED * side * side):
                return x0, y0, side
            self.counters.tiles_skipped += 1
        return None

    def __call__(self, image: np.ndarray) -> list[TrackedPerson]:
        """This frame's people of ``image`` (H, W, 3) uint8 RGB, oldest track first."""
        check_rgb(image)
        self.counters.frames += 1
        if not self.track:
            self.people = []
        people, lost = self._track(image)
        self._since_detection += 1
        known = {p.track_id for p in people}
        had_lost = bool(lost)
        if not people or lost or self._since_detection >= self.detect_every:
            self._add_detected(image, people, lost)
        elif self.tile_every and self.counters.frames % self.tile_interval == 0 and len(people) < self.max_people:
            self._search_tile(image, people, lost)
        if had_lost or any(p.track_id not in known for p in people):  # somebody new: search at full pace again
            self.tile_interval, self._sweep_found = self.tile_every, True
        self.people = people
        return list(people)

    def _search_tile(self, image: np.ndarray, people: list[TrackedPerson], lost: list[TrackedPerson]) -> None:
        """Run the detector on the sweep's next tile; a finished sweep that found nobody new slows the next."""
        tiles = square_tiles((image.shape[1], image.shape[0]), self.tile_fraction)
        sweep = self._tile_index // len(tiles)
        tile = self._next_tile(tiles, people)
        if tile is not None:
            self._add_detected(image, people, lost, tile)
        if self._tile_index // len(tiles) != sweep:  # the sweep's last tile was taken (or skipped)
            if not self._sweep_found:
                self.tile_interval = min(2 * self.tile_interval, self.tile_every * self.tile_backoff)
            self._sweep_found = False


@dataclass
class ViewPeople:
    """One view's people: keypoints (P, 17, 2) image px, confidence (P, 17), maps (P, 17, h, w), per-camera ids."""

    keypoints: np.ndarray
    confidence: np.ndarray
    heatmaps: np.ndarray
    track_ids: list[int] = field(default_factory=list)


class MultiPersonHeatmapSource:
    """The graph's 2D stage for several people per view (one ``MultiPersonPose`` per camera name).

    ``source(images, grids, sigma)``: images V (H, W, 3) uint8 RGB, grids the V heatmap-grid cameras
    (``heatmap_camera`` of each image camera) -> V ``ViewPeople`` in H36M17 order; sigma (grid px) is
    used by ``mode='gaussian'`` only. Maps are zero for joints below ``min_confidence``. A view with
    nobody gives P = 0. Tracker parameters are passed on to ``MultiPersonPose``.
    """

    def __init__(self, mode: str = "model", min_confidence: float = 0.0, **tracker: object) -> None:
        if mode not in HEATMAP_MODES:
            raise MvposeError(f"parameter 'heatmaps' must be one of {HEATMAP_MODES}, got {mode!r}")
        self.mode, self.min_confidence, self._tracker_args = mode, float(min_confidence), tracker
        self.trackers: dict[str, MultiPersonPose] = {}
        self._shared: tuple[PersonDetector, LandmarkModel] | None = None

    def _tracker(self, name: str) -> MultiPersonPose:
        tracker = self.trackers.get(name)
        if tracker is None:
            if self._shared is None:  # the interpreters are stateless between calls: one pair serves every camera
                first = MultiPersonPose(**self._tracker_args)
                self._shared = (first.detector, first.landmark_model)
                tracker = first
            else:
                tracker = MultiPersonPose(**self._tracker_args, detector=self._shared[0],
                                          landmark_model=self._shared[1])
            self.trackers[name] = tracker
        return tracker

    def __call__(self, images, grids, sigma: float) -> list[ViewPeople]:
        """Every view's people of one synchronized set; see the class docstring."""
        if len(images) != len(grids):
            raise MvposeError(f"multi-person source: {len(images)} images for {len(grids)} heatmap cameras")
        return [self.view(image, grid, sigma) for image, grid in zip(images, grids)]

    def view(self, image: np.ndarray, grid, sigma: float) -> ViewPeople:
        """One camera's people (``grid``: its heatmap-grid camera, whose ``name`` keys the tracker)."""
        people = self._tracker(grid.name)(image)
        size, grid_size = (image.shape[1], image.shape[0]), (grid.width, grid.height)
        if not people:
            return ViewPeople(np.zeros((0, 17, 2)), np.zeros((0, 17)), np.zeros((0, 17, grid.height, grid.width),
                                                                                 np.float32), [])
        points = np.stack([p.landmarks.h36m17[0] for p in people])
        conf = np.stack([p.landmarks.h36m17[1] for p in people])
        if self.mode == "model":
            maps = np.stack([grid_heatmaps(p.landmarks, size, grid_size, min_confidence=self.min_confidence)
                             for p in people])
        else:
            amp = np.where(conf >= self.min_confidence, conf, 0.0)
            maps = keypoints_to_heatmaps(points, amp, size, grid_size, sigma)
        return ViewPeople(points, conf, maps, [p.track_id for p in people])
