"""The small-people tile search slows down after sweeps that found nobody new, and speeds up again.

Real models on a real frame of the shared clip (cam01's first frame: the performer, found by the whole
frame, and a small bystander at the left, found only in a tile); skips without the models or the clip.
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.core.detectors.pose_detector import square_tiles
from mvpose_ros.errors import MvposeError

VIDEO = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "video" / "pose2sim_single"
HAS_MODELS = all(importlib.util.find_spec(m) is not None for m in ("mediapipe", "ai_edge_litert"))
pytestmark = pytest.mark.skipif(not HAS_MODELS, reason="mediapipe (holds the .tflite models) or ai-edge-litert "
                                                       "is not installed: pip install .[blazepose]")


@pytest.fixture(scope="module")
def frame():
    if not VIDEO.exists():
        pytest.skip(f"real clip missing: {VIDEO} (the shared data folder is not next to the repository)")
    from mvpose_ros.core.detectors.blazepose import iter_video_frames

    return next(iter(iter_video_frames([VIDEO / "cam01.mp4"])))[0]


def test_backoff_out_of_range_is_a_named_error():
    from mvpose_ros.core.detectors.multi_person import MultiPersonPose

    with pytest.raises(MvposeError, match="tile_backoff"):
        MultiPersonPose(tile_every=1, tile_backoff=0)


def test_empty_sweeps_double_the_tile_interval_and_a_lost_track_resets_it(frame):
    from mvpose_ros.core.detectors.multi_person import MultiPersonPose

    image = frame[::2, ::2].copy()  # half size, as people_2d_node decodes: fewer, cheaper frames per sweep
    tiles = len(square_tiles((image.shape[1], image.shape[0])))
    tracker = MultiPersonPose(detect_every=1000, tile_every=1, tile_backoff=4)
    steady = MultiPersonPose(detect_every=1000, tile_every=1, detector=tracker.detector,
                             landmark_model=tracker.landmark_model)  # tile_backoff 1: the search before
    intervals, runs = [], []
    for _ in range(5 * tiles):
        found, same = tracker(image), steady(image)
        intervals.append(tracker.tile_interval)
        runs.append(tracker.counters.tile_runs)
        assert [p.track_id for p in found] == [p.track_id for p in same]  # the same people either way
    assert len(tracker.people) == 2 and steady.tile_interval == 1  # performer and bystander
    # sweep 1 found the bystander (no slow-down), sweep 2 found nobody: 2 frames per tile, then 4 (the cap)
    assert intervals[tiles - 1] == 1 and intervals[-1] == 4 and sorted(set(intervals)) == [1, 2, 4]
    assert intervals == sorted(intervals)
    assert runs[-1] < steady.counters.tile_runs  # fewer detector runs on tiles for the same people
    tracker(np.zeros_like(image))  # nobody: both tracks are lost
    assert tracker.tile_interval == 1
