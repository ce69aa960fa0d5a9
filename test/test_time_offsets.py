"""Frame offsets of unsynchronized cameras are recovered from their 2D detections."""

import numpy as np
import pytest

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.timing.time_offsets import estimate_frame_offsets, shifted_views
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import load_motion


def detections_with_offsets(offsets, frames=60, noise_px=1.0, seed=0):
    """What each camera's video shows at its frame m when it started offsets[v] frames early."""
    rig = load_shipped_rig("h36m_S9")
    joints = load_motion("builtin").joints[::2][: frames + max(offsets)]  # (F, J, 3) m, 25 fps
    uv = np.moveaxis(rig.project(joints), 0, 1)  # (F, V, J, 2)
    video = np.stack([uv[max(offsets) - o: max(offsets) - o + frames, v] for v, o in enumerate(offsets)], axis=1)
    rng = np.random.default_rng(seed)
    return rig, video + rng.normal(0, noise_px, video.shape)


@pytest.mark.parametrize("offsets", [(0, 3, 0, 5), (2, 0, 0, 0), (0, 0, 0, 0)])
def test_offsets_are_recovered(offsets):
    rig, video = detections_with_offsets(offsets)
    estimate = estimate_frame_offsets(video, None, rig, max_shift=6)
    assert estimate.offsets == offsets
    assert estimate.reprojection_px < 3.0
    if any(offsets):
        assert estimate.reprojection_px_unshifted > 1.2 * estimate.reprojection_px


def test_shifted_views_align_the_series():
    series = np.arange(10, dtype=float)[:, None, None, None] * np.ones((1, 2, 1, 1))
    aligned = shifted_views(series, np.array([0, 2]))
    assert aligned.shape[0] == 8 and np.all(aligned[:, 1] - aligned[:, 0] == 2)


def test_bad_input_names_the_problem():
    rig = load_shipped_rig("h36m_S9")
    with pytest.raises(MvposeError, match="detections must be"):
        estimate_frame_offsets(np.zeros((30, 3, 17, 2)), None, rig)
    with pytest.raises(MvposeError, match="too few"):
        estimate_frame_offsets(np.zeros((10, 4, 17, 2)), None, rig, max_shift=10)
