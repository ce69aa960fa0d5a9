"""BlazePose's own models run directly (LiteRT): anchors, NMS, crops, landmarks, heatmaps, multi-person tracking.

The pure parts run everywhere; the model tests need mediapipe (its wheel holds the .tflite files) and
ai-edge-litert, the real-frame tests also the shared Pose2Sim clip; each skips with the reason.
"""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.core.detectors.pose_detector import (
    PersonRoi,
    box_iou,
    decode_anchors,
    letterbox_affine,
    square_tiles,
    ssd_anchors,
    weighted_nms,
)
from mvpose_ros.core.detectors.pose_landmarks import refine_from_heatmaps
from mvpose_ros.core.heatmaps.maps import apply_affine, argmax_subpixel, render_gaussians
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.errors import MvposeError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
VIDEO = SHARED / "data" / "video" / "pose2sim_single"
HAS_MODELS = all(importlib.util.find_spec(m) is not None for m in ("mediapipe", "ai_edge_litert"))
needs_models = pytest.mark.skipif(not HAS_MODELS, reason="mediapipe (holds the .tflite models) or ai-edge-litert "
                                                          "is not installed: pip install .[blazepose]")
PELVIS = H36M17.index("pelvis")


def test_anchors_are_the_cell_centres_of_three_grids():
    anchors = ssd_anchors()
    assert anchors.shape == (2254, 2)
    assert np.array_equal(anchors[0], anchors[1]) and np.allclose(anchors[0], [4.0, 4.0])  # stride 8, 2 per cell
    assert np.allclose(anchors[2], [12.0, 4.0])
    assert np.allclose(anchors[1568], [8.0, 8.0])  # first 14x14 cell (stride 16)
    assert np.allclose(anchors[1568 + 392:1568 + 392 + 6], [16.0, 16.0])  # 7x7 grid: 6 anchors per cell
    assert np.allclose(anchors[-1], [208.0, 208.0])


def test_letterbox_fits_the_long_side_and_centres_the_short_one():
    A, (w, h) = letterbox_affine((1080, 1920))
    assert (w, h) == (126, 224)
    corners = apply_affine(A, np.array([[[-0.5, -0.5], [1079.5, 1919.5]]]))[0]
    assert np.allclose(corners, [[49 - 0.5, -0.5], [49 + 126 - 0.5, 223.5]])


def test_tiles_cover_the_image_with_overlap():
    tiles = square_tiles((1080, 1920))
    assert len(tiles) == 15 and {t[2] for t in tiles} == {540}
    covered = np.zeros((1920, 1080), bool)
    for x, y, side in tiles:
        assert 0 <= x <= 1080 - side and 0 <= y <= 1920 - side
        covered[y:y + side, x:x + side] = True
    assert covered.all()
    assert square_tiles((300, 200), 1.0) == [(0, 0, 200), (100, 0, 200)]
    with pytest.raises(MvposeError, match="tile fraction"):
        square_tiles((10, 10), 0.0)


def test_decode_puts_boxes_and_keypoints_relative_to_their_anchor():
    anchors = np.array([[4.0, 4.0], [100.0, 60.0], [200.0, 20.0]])
    raw = np.zeros((3, 12))
    raw[1] = [2.0, -1.0, 40.0, 20.0, 0.0, 30.0, 1.0, -30.0, 0, 0, 0, 0]
    logits = np.array([-5.0, 3.0, 0.0])  # scores 0.007, 0.95, 0.5
    boxes, points, scores = decode_anchors(raw, logits, anchors, min_score=0.6)
    assert boxes.shape == (1, 4) and points.shape == (1, 4, 2)
    assert np.allclose(boxes[0], [81.5, 48.5, 121.5, 68.5])  # centre (101.5, 58.5) in pixel-centre coordinates
    assert np.allclose(points[0, :2], [[99.5, 89.5], [100.5, 29.5]])
    assert np.isclose(scores[0], 1 / (1 + np.exp(-3.0)))


def test_weighted_nms_merges_overlaps_by_score_and_keeps_separate_people():
    boxes = np.array([[0, 0, 10, 10], [2, 0, 12, 10], [50, 50, 60, 60]], dtype=float)
    points = np.stack([np.full((4, 2), 0.0), np.full((4, 2), 4.0), np.full((4, 2), 55.0)])
    scores = np.array([0.9, 0.3, 0.8])
    merged, kp, best = weighted_nms(boxes, points, scores, iou_threshold=0.3)
    assert len(best) == 2 and np.allclose(best, [0.9, 0.8])
    assert np.allclose(merged[0], [0.5, 0, 10.5, 10])  # (0.9 * 0 + 0.3 * 2) / 1.2
    assert np.allclose(kp[0], 1.0) and np.allclose(kp[1], 55.0)
    assert np.isclose(box_iou(boxes[0], boxes[1:2])[0], 80 / 120)
    one, _, _ = weighted_nms(boxes, points, scores, max_detections=1)
    assert len(one) == 1
    empty = weighted_nms(np.zeros((0, 4)), np.zeros((0, 4, 2)), np.zeros(0))
    assert [a.shape for a in empty] == [(0, 4), (0, 4, 2), (0,)]


def test_roi_turns_the_person_upright():
    upright = PersonRoi.from_keypoints(np.array([500.0, 900.0]), np.array([500.0, 500.0]))
    assert np.isclose(upright.rotation, 0.0) and np.isclose(upright.size, 1000.0)
    A = upright.crop_to_image(256)
    assert np.allclose(apply_affine(A, np.array([[[127.5, 127.5], [-0.5, -0.5]]]))[0], [[500, 900], [0, 400]])
    leaning = PersonRoi.from_keypoints(np.array([0.0, 0.0]), np.array([100.0, -100.0]))  # up and to the right
    assert np.isclose(leaning.rotation, np.pi / 4)
    up_in_crop = apply_affine(leaning.crop_to_image(256), np.array([[[127.5, 0.0], [127.5, 127.5]]]))[0]
    direction = up_in_crop[0] - up_in_crop[1]
    assert np.allclose(direction / np.linalg.norm(direction), [np.sqrt(0.5), -np.sqrt(0.5)])
    with pytest.raises(MvposeError, match="degenerate"):
        PersonRoi.from_keypoints(np.zeros(2), np.zeros(2))


def test_refinement_moves_points_to_the_heatmap_centroid():
    truth = np.array([[20.3, 30.6], [5.0, 5.0], [40.2, 10.7]])
    maps = render_gaussians(truth, 64, 64, 1.0)  # (3, 64, 64), peak 1
    maps[1] *= 0.3  # below the refinement threshold: kept
    start = truth + np.array([[1.2, -0.9], [1.0, 1.0], [-1.4, 1.1]])
    refined = refine_from_heatmaps(start, maps)
    assert np.abs(refined[[0, 2]] - truth[[0, 2]]).max() < 0.1  # a 7x7 window off-centre by a cell: slight bias
    assert np.allclose(refined[1], start[1])
    off = refine_from_heatmaps(np.array([[-10.0, 3.0], [3.0, 3.0], [3.0, 70.0]]), maps)
    assert np.allclose(off[[0, 2]], [[-10.0, 3.0], [3.0, 70.0]])


@pytest.mark.parametrize("bad", [{"detect_every": 0}, {"max_people": 0}, {"tile_every": -1},
                                 {"min_pose_score": 1.5}, {"tile_fraction": 0.0}, {"min_height": 1.0}])
def test_tracker_parameters_are_checked_before_any_model_loads(bad):
    from mvpose_ros.core.detectors.multi_person import MultiPersonPose

    with pytest.raises(MvposeError, match=f"'{next(iter(bad))}' is out of range"):
        MultiPersonPose(**bad)


def test_missing_litert_names_the_extra(monkeypatch):
    from mvpose_ros.core.detectors.litert import TfliteModel

    monkeypatch.setitem(sys.modules, "ai_edge_litert", None)
    monkeypatch.setitem(sys.modules, "ai_edge_litert.interpreter", None)
    with pytest.raises(MvposeError, match=r"ai-edge-litert.*pip install \.\[blazepose\]"):
        TfliteModel(Path("pose_detection.tflite"))


@pytest.fixture(scope="module")
def models():
    if not HAS_MODELS:
        pytest.skip("mediapipe (holds the .tflite models) or ai-edge-litert is not installed: pip install .[blazepose]")
    from mvpose_ros.core.detectors.pose_detector import PersonDetector
    from mvpose_ros.core.detectors.pose_landmarks import LandmarkModel

    return PersonDetector(), LandmarkModel()


@needs_models
def test_bad_images_and_blank_images(models):
    detector, landmarks = models
    assert detector.detect(np.full((480, 320, 3), 127, np.uint8)) == []
    with pytest.raises(MvposeError, match="uint8 RGB"):
        detector.detect(np.zeros((10, 10), np.uint8))
    with pytest.raises(MvposeError, match="uint8 RGB"):
        landmarks.run(np.zeros((10, 10, 3), np.float32), PersonRoi(np.zeros(2), 10.0, 0.0))


@pytest.fixture(scope="module")
def frames():
    """{frame index: 4 RGB views} for frames 0, 1 and 40 of the shared clip."""
    if not VIDEO.exists():
        pytest.skip(f"real clip missing: {VIDEO} (the shared data folder is not next to the repository)")
    from mvpose_ros.core.detectors.blazepose import iter_video_frames

    picked = {}
    for k, images in enumerate(iter_video_frames([VIDEO / f"cam0{i}.mp4" for i in range(1, 5)])):
        if k in (0, 1, 40):
            picked[k] = images
        if k >= 40:
            break
    return picked


@pytest.fixture(scope="module")
def legacy(frames):
    """The legacy MediaPipe path's 33 landmarks and visibility on frames 0 and 40."""
    if importlib.util.find_spec("mediapipe") is None:
        pytest.skip("mediapipe is not installed (pip install .[blazepose])")
    from mvpose_ros.core.detectors.blazepose import BlazePoseDetector

    with BlazePoseDetector() as detector:
        return {k: [detector.detect(im) for im in frames[k]] for k in (0, 40)}


@needs_models
def test_main_person_found_in_every_view_near_the_legacy_path(models, frames, legacy):
    detector, landmark_model = models
    errors = []
    for k in (0, 40):
        for image, reference in zip(frames[k], legacy[k]):
            found = detector.detect(image)
            assert len(found) >= 1 and found[0].score > 0.7
            hip = found[0].keypoints[0]
            # the detector's hip centre is rough: within a tenth of the crop (about 100 px) of the landmarks' one
            assert np.linalg.norm(hip - reference.landmarks[[23, 24]].mean(axis=0)) < 0.1 * found[0].roi().size
            person = landmark_model.run(image, found[0].roi())
            assert person.pose_score > 0.5 and person.landmarks.shape == (39, 2)
            assert person.heatmaps.shape == (39, 64, 64)
            visible = reference.visibility > 0.5
            error = np.linalg.norm(person.landmarks[:33] - reference.landmarks, axis=1)[visible]
            assert np.median(error) < 10.0  # px, on bodies about 1,500 px tall
            errors.append(error)
    assert np.median(np.concatenate(errors)) < 6.0


@needs_models
def test_grid_heatmaps_peak_at_the_keypoints(models, frames):
    from mvpose_ros.core.detectors.blazepose import image_to_grid
    from mvpose_ros.core.detectors.pose_landmarks import grid_heatmaps

    detector, landmark_model = models
    image = frames[0][2]
    size = (image.shape[1], image.shape[0])
    person = landmark_model.run(image, detector.detect(image)[0].roi())
    maps = grid_heatmaps(person, size, (108, 192))
    assert maps.shape == (17, 192, 108) and maps.dtype == np.float32
    keypoints, confidence = person.h36m17
    uv, peak = argmax_subpixel(maps)
    strong = confidence > 0.8
    offset = np.linalg.norm(uv - image_to_grid(keypoints, size, (108, 192)), axis=-1)[strong]
    assert strong.sum() >= 12 and np.median(offset) < 0.6  # grid px (10 image px each)
    assert np.all(peak[strong] > 0.3) and np.all(peak <= 1.0)
    assert np.all(grid_heatmaps(person, size, (108, 192), min_confidence=1.01) == 0)


@needs_models
def test_two_people_in_one_image_give_two_people(frames):
    from mvpose_ros.core.detectors.multi_person import MultiPersonHeatmapSource, MultiPersonPose

    left, right = frames[0][0], frames[40][2][:, :1080]  # two frames side by side: 2160 x 1920
    image = np.ascontiguousarray(np.concatenate([left, right], axis=1))
    tracker = MultiPersonPose()
    people = tracker(image)
    assert len(people) == 2 and {p.track_id for p in people} == {0, 1}
    pelvis = sorted(p.landmarks.h36m17[0][PELVIS, 0] for p in people)
    assert pelvis[0] < 1080 < pelvis[1]  # one person per half
    assert tracker.counters.detector_runs == 1 and tracker.counters.landmark_runs == 2

    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.core.heatmaps.grid import heatmap_camera

    grid = heatmap_camera(load_shipped_rig("pose2sim_single")[0], 54, 96)
    source = MultiPersonHeatmapSource()
    (view,) = source([image], [grid], sigma=1.5)
    assert view.keypoints.shape == (2, 17, 2) and view.heatmaps.shape == (2, 17, 96, 54)
    blank = source.view(np.zeros((1920, 1080, 3), np.uint8), heatmap_camera(load_shipped_rig("pose2sim_single")[1],
                                                                             54, 96), 1.5)
    assert blank.keypoints.shape == (0, 17, 2) and blank.heatmaps.shape == (0, 17, 96, 54)
    gauss = MultiPersonHeatmapSource(mode="gaussian")([image], [grid], sigma=1.5)[0]
    assert np.allclose(gauss.keypoints, view.keypoints)
    with pytest.raises(MvposeError, match="'heatmaps' must be one of"):
        MultiPersonHeatmapSource(mode="crops")


@needs_models
def test_tracked_crop_skips_the_detector(frames):
    from mvpose_ros.core.detectors.multi_person import MultiPersonPose

    tracker = MultiPersonPose(detect_every=10)
    first = tracker(frames[0][0])
    second = tracker(frames[1][0])
    assert len(first) == len(second) == 1 and first[0].track_id == second[0].track_id == 0
    assert first[0].detected and not second[0].detected and second[0].frames == 2
    assert tracker.counters.detector_runs == 1 and tracker.counters.landmark_runs == 2
    fresh = MultiPersonPose()(frames[1][0])[0]  # the same frame from a detection
    moved = np.linalg.norm(second[0].landmarks.landmarks[:33] - fresh.landmarks.landmarks[:33], axis=1)
    assert np.median(moved) < 10.0
    every = MultiPersonPose(detect_every=1)
    every(frames[0][0])
    every(frames[1][0])
    assert every.counters.detector_runs == 2 and every.counters.landmark_runs == 2  # detection of a tracked person
    static = MultiPersonPose(track=False)  # BlazePose's static image mode: every frame from a detection
    static(frames[0][0])
    assert static(frames[1][0])[0].detected and static.counters.detector_runs == 2
    lost = tracker(np.zeros_like(frames[1][0]))  # nobody: the track is lost and the detector looks again
    assert lost == [] and tracker.counters.tracks_lost == 1 and tracker.counters.detector_runs == 2


@pytest.fixture(scope="module")
def cam01_start():
    """The first 6 frames of cam01 (a bystander, masked and about 400 px tall, stands at the left)."""
    if not VIDEO.exists():
        pytest.skip(f"real clip missing: {VIDEO} (the shared data folder is not next to the repository)")
    from mvpose_ros.core.detectors.blazepose import iter_video_frames

    return [images[0] for _, images in zip(range(6), iter_video_frames([VIDEO / "cam01.mp4"]))]


@needs_models
def test_tiles_find_the_small_bystander_the_whole_frame_misses(models, cam01_start):
    from mvpose_ros.core.detectors.multi_person import MultiPersonPose

    detector, _ = models
    image = cam01_start[0]
    assert len(detector.detect(image)) == 1  # the performer only
    in_tile = detector.detect(image, (0, 345, 540))
    assert any(d.keypoints[0, 0] < 200 and 345 < d.keypoints[0, 1] < 885 for d in in_tile)  # image px
    tracker = MultiPersonPose(tile_every=1)
    counts = [len(tracker(im)) for im in cam01_start]
    assert counts[0] == 1 and counts[-1] == 2  # the sweep reaches the bystander's tile (the 4th) on frame 5
    bystander = [p for p in tracker.people if p.track_id != 0]
    assert len(bystander) == 1 and bystander[0].landmarks.h36m17[0][PELVIS, 0] < 200
    assert tracker.counters.tile_runs == 5 and tracker.counters.detector_runs == 1
