"""The training crops keep the left/right cue (issue 18): what the network sees at a right joint is the renderer's
red limb colour and at a left joint its blue one, after cropping and ImageNet normalization (no channel swap,
no mirror without a label swap)."""

import numpy as np
import pytest

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.fusion.inputs import IMAGENET_MEAN, IMAGENET_STD, CropSpec
from mvpose_ros.core.heatmaps.maps import apply_affine
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.io.synthetic import SyntheticScene, load_motion
from mvpose_ros.training.dataset import MultiViewDataset

SPEC = CropSpec(input_size=64, heatmap_size=16, sigma=1.0)
LIMB_JOINTS = ("knee", "ankle", "elbow", "wrist")


@pytest.fixture(scope="module")
def data():
    rig = load_shipped_rig("h36m_S9")
    motion = load_motion("builtin")
    return MultiViewDataset.from_scene(SyntheticScene(rig, motion, []), np.arange(0, 400, 40), SPEC)


def _colour_at_labels(data: MultiViewDataset, joint: str) -> np.ndarray:
    """(K, 3) RGB in [0, 1] of the network input at the visible labels of ``joint``, from ``__getitem__``."""
    j = H36M17.joint_names.index(joint)
    images = np.stack([data[i]["images"].numpy() for i in range(len(data))])  # (N, V, 3, S, S) normalized
    rgb = np.moveaxis(images, 2, -1) * IMAGENET_STD + IMAGENET_MEAN
    uv = np.round(apply_affine(data.crop_affines, data.keypoints_2d[:, :, j:j + 1])[:, :, 0]).astype(int)  # crop px
    ok = data.visibility[:, :, j] & ((uv >= 0) & (uv < SPEC.input_size)).all(-1)
    n, v = np.nonzero(ok)
    return rgb[n, v, uv[n, v, 1], uv[n, v, 0]]


@pytest.mark.parametrize("name", LIMB_JOINTS)
def test_right_joints_sit_on_red_and_left_joints_on_blue(data, name):
    right, left = _colour_at_labels(data, "r_" + name), _colour_at_labels(data, "l_" + name)
    assert len(right) >= 10 and len(left) >= 10
    # Most labels sit on their own limb (the rest: the other limb drawn in front, which visibility ignores).
    assert np.mean(right[:, 0] > right[:, 2] + 0.15) > 0.7
    assert np.mean(left[:, 2] > left[:, 0] + 0.15) > 0.7
