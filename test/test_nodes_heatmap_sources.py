"""Pure pieces behind fusion_node and rpsm_node: ground-truth heatmaps, previews, epipolar fusion, 3D pose."""

import numpy as np
import pytest

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth
from mvpose_ros.core.heatmaps.maps import argmax_subpixel
from mvpose_ros.core.pose3d.estimate import estimate_pose
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.core.pose3d.pictorial import RpsmConfig
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import load_motion
from mvpose_ros.stages.heatmap_sources import EpipolarFuser, preview_rgb


@pytest.fixture(scope="module")
def scene():
    rig = load_shipped_rig("h36m_S9")
    return rig, [heatmap_camera(c, 64, 64) for c in rig], load_motion().joints


def test_ground_truth_heatmaps_peak_at_the_projections(scene):
    rig, grids, joints = scene
    assert all((g.width, g.height) == (64, 64) for g in grids)
    maps = render_ground_truth(joints[7], grids, 2.0)
    assert maps.shape == (4, 17, 64, 64) and maps.dtype == np.float32
    uv, peak = argmax_subpixel(maps, "gaussian")
    np.testing.assert_allclose(uv, np.stack([g.project(joints[7]) for g in grids]), atol=1e-3)
    # the heatmap grid is the image grid resized: the same point lands at scaled pixel centres
    image_uv = rig[0].project(joints[7])
    scale = np.array([64 / rig[0].width, 64 / rig[0].height])  # 1000 x 1002 images
    np.testing.assert_allclose(uv[0], (image_uv + 0.5) * scale - 0.5, atol=1e-3)
    hidden = joints[7].copy()
    hidden[3] = np.nan
    assert np.all(render_ground_truth(hidden, grids, 2.0)[:, 3] == 0)
    with pytest.raises(MvposeError, match="one grid size"):
        render_ground_truth(joints[7], [grids[0], heatmap_camera(rig[1], 32, 32)], 2.0)


def test_preview_is_rgb_colour_mapped_max_over_joints(scene):
    _, grids, joints = scene
    maps = render_ground_truth(joints[0], grids, 2.0)[0]
    image = preview_rgb(maps)
    assert image.shape == (64, 64, 3) and image.dtype == np.uint8
    v, u = np.unravel_index(np.argmax(maps.max(0)), (64, 64))
    assert tuple(image[v, u]) != tuple(image[0, 0])  # hot peak vs cold background
    assert image[0, 0, 2] > image[0, 0, 0]  # JET's cold end is blue (RGB order)
    assert np.all(preview_rgb(np.zeros((17, 8, 8))) == preview_rgb(np.zeros((17, 8, 8)))[0, 0])


def test_epipolar_fusion_keeps_peaks_and_restores_a_lost_view(scene):
    _, grids, joints = scene
    maps = render_ground_truth(joints[3], grids, 2.0)
    damaged = maps.copy()
    damaged[1, 5] = 0.0  # view 1 lost joint 5
    fused = EpipolarFuser("max")(damaged, grids)
    assert fused.shape == maps.shape
    uv, _ = argmax_subpixel(fused[1, 5:6], "none")
    target = grids[1].project(joints[3][5:6])
    assert np.linalg.norm(uv - target) < 2.5  # the other views' epipolar lines cross at the joint
    with pytest.raises(MvposeError, match="epipolar reduction"):
        EpipolarFuser("median")


@pytest.mark.parametrize("method,bound_mm", [("triangulation", 1.0), ("psm", 150.0), ("rpsm", 10.0)])
def test_estimate_pose_recovers_ground_truth(scene, method, bound_mm):
    _, grids, joints = scene
    priors = LimbPriors.default()
    errors = []
    for frame in (0, 200, 400):
        pose, confidence = estimate_pose(render_ground_truth(joints[frame], grids, 2.0), grids, method,
                                         RpsmConfig(), priors)
        assert pose.shape == (17, 3) and confidence.shape == (17,) and np.all(confidence > 0.5)
        errors.append(np.linalg.norm(pose - joints[frame], axis=-1).mean() * 1000)
    assert max(errors) < bound_mm, errors


def test_estimate_pose_with_one_view_gives_nan_and_zero_confidence(scene):
    _, grids, joints = scene
    maps = render_ground_truth(joints[0], grids[:1], 2.0)
    pose, confidence = estimate_pose(maps, grids[:1], "triangulation", RpsmConfig(), None)
    assert np.all(np.isnan(pose)) and np.all(confidence == 0)
    with pytest.raises(MvposeError, match="method"):
        estimate_pose(maps, grids[:1], "dlt", RpsmConfig(), None)


def test_network_source_runs_a_checkpoint_with_its_epipolar_fusion(scene, tmp_path):
    import torch

    from mvpose_ros.core.fusion import build_model, save_checkpoint
    from mvpose_ros.io.render import render_view
    from mvpose_ros.stages.heatmap_sources import NetworkSource

    rig, _, joints = scene
    torch.manual_seed(0)
    config = {"backbone": {"depth": 18, "base_width": 8, "deconv_layers": 2, "deconv_filters": 16},
              "fusion": {"kind": "epipolar", "num_views": 4, "heatmap_size": [16, 16], "reduce": "max"}}
    save_checkpoint(tmp_path / "tiny.pt", build_model(config))
    source = NetworkSource(str(tmp_path / "tiny.pt"), (128, 128))
    small = rig.scaled(0.2)
    images = [render_view(cam, joints[0]) for cam in small]
    grids = [source.grid_camera(c) for c in small]
    assert source.heatmap_size == (16, 16) and all((g.width, g.height) == (16, 16) for g in grids)
    maps = source(images, small)
    assert maps.shape == (4, 17, 16, 16) and maps.dtype == np.float32 and np.all(np.isfinite(maps))
    fused_cameras = source.model.fusion.grid is not None  # set_cameras ran with the grid cameras
    three = source(images[:3], small.cameras[:3])  # fewer views than the fusion was built for: backbone only
    assert fused_cameras and three.shape == (3, 17, 16, 16)
    import cv2

    from mvpose_ros.core.fusion.inputs import normalize_images

    with torch.no_grad():
        x = normalize_images(np.stack([cv2.resize(im, (128, 128), interpolation=cv2.INTER_AREA) for im in images]))
        np.testing.assert_allclose(three, source.model.backbone(x[:3]).numpy(), rtol=1e-4, atol=1e-5)


def test_set_source_is_the_one_its_parameters_name(scene):
    from mvpose_ros.core.heatmaps.corruption import corruption_preset, render_corrupted
    from mvpose_ros.stages.heatmap_sources import SetHeatmapSource

    rig, grids, joints = scene
    clean = SetHeatmapSource("ground_truth", (64, 64), 2.0)
    assert not clean.needs_images
    from mvpose_ros.stages.heatmap_sources import camera_key

    assert [camera_key(clean.grid_camera(c)) for c in rig] == [camera_key(g) for g in grids]
    np.testing.assert_array_equal(clean(grids, ground_truth=joints[7]), render_ground_truth(joints[7], grids, 2.0))
    noisy = SetHeatmapSource("ground_truth", (64, 64), 2.0, corruption="realistic", corruption_seed=5)
    expected = render_corrupted(joints[7], grids, (64, 64), 2.0, corruption_preset("realistic", 5), 123)
    np.testing.assert_array_equal(noisy(grids, ground_truth=joints[7], stamp_ns=123), expected)
    assert not np.array_equal(expected, render_ground_truth(joints[7], grids, 2.0))
    with pytest.raises(MvposeError, match="parameter 'checkpoint' is needed for source 'network'"):
        SetHeatmapSource("network", (64, 64), 2.0)
    with pytest.raises(MvposeError, match="parameter 'corruption' applies to source 'ground_truth' only"):
        SetHeatmapSource("network", (64, 64), 2.0, checkpoint="x.pt", corruption="realistic")
    with pytest.raises(MvposeError, match="parameter 'source' must be one of"):
        SetHeatmapSource("openpose", (64, 64), 2.0)
