"""HeatmapStage: fusion_node's source and epipolar fusion from its parameters, on a set's messages, timed."""

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed")

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth  # noqa: E402
from mvpose_ros.errors import MvposeError  # noqa: E402
from mvpose_ros.io.synthetic import load_motion  # noqa: E402
from mvpose_ros.ros.convert import array_to_image, camera_info_to_camera  # noqa: E402
from mvpose_ros.ros.graph_params import FUSION_PARAMS  # noqa: E402
from mvpose_ros.ros.heatmap_stage import HeatmapStage  # noqa: E402
from mvpose_ros.stages.heatmap_sources import EpipolarFuser, NetworkSource  # noqa: E402

DEFAULTS = {spec.name: spec.default for spec in FUSION_PARAMS}


def test_ground_truth_stage_renders_on_its_grid_views_and_times_each_step():
    rig, joints = load_shipped_rig("h36m_S9"), load_motion().joints[0]
    stage = HeatmapStage(DEFAULTS | {"heatmap_width": 64, "heatmap_height": 48})
    assert not stage.needs_images and stage.fuse is None
    views = [stage.grid_view(cam) for cam in rig]
    grids = [g for g, _ in views]
    assert all((g.width, g.height) == (64, 48) and (i.width, i.height) == (64, 48) for g, i in views)
    np.testing.assert_allclose(camera_info_to_camera(views[0][1], rig[0]).K, heatmap_camera(rig[0], 64, 48).K)
    maps = stage(grids, None, joints, 0)
    np.testing.assert_allclose(maps, render_ground_truth(joints, grids, 2.0))
    assert stage.seconds["source"] > 0
    fused = HeatmapStage(DEFAULTS | {"epipolar": "sum"})
    grids = [fused.grid_view(cam)[0] for cam in rig]
    np.testing.assert_allclose(fused(grids, None, joints, 0),
                               EpipolarFuser("sum")(render_ground_truth(joints, grids, 2.0), grids), rtol=1e-6)
    assert fused.seconds["epipolar"] > 0


def test_a_parameter_error_names_the_node():
    with pytest.raises(MvposeError, match="^fusion_node: parameter 'corruption' applies to source 'ground_truth'"):
        HeatmapStage(DEFAULTS | {"source": "blazepose", "corruption": "realistic"})


def test_network_stage_decodes_each_image_message_and_names_a_bad_one(tmp_path):
    import torch

    from mvpose_ros.core.fusion import build_model, save_checkpoint
    from mvpose_ros.io.render import render_view

    torch.manual_seed(0)
    config = {"backbone": {"depth": 18, "base_width": 8, "deconv_layers": 2, "deconv_filters": 16},
              "fusion": {"kind": "epipolar", "num_views": 4, "heatmap_size": [16, 16], "reduce": "max"}}
    save_checkpoint(tmp_path / "tiny.pt", build_model(config))
    stage = HeatmapStage(DEFAULTS | {"source": "network", "checkpoint": str(tmp_path / "tiny.pt"),
                                     "input_width": 128, "input_height": 128})
    small = load_shipped_rig("h36m_S9").scaled(0.2)
    images = [render_view(cam, load_motion().joints[0]) for cam in small]
    grids = [stage.grid_view(cam)[0] for cam in small]
    rgb = [(array_to_image(im, "rgb8"), f"/cam_{k}/sync/image_raw") for k, im in enumerate(images)]
    bgr = [(array_to_image(np.ascontiguousarray(im[..., ::-1]), "bgr8"), t) for im, (_, t) in zip(images, rgb)]
    assert stage.needs_images
    maps = stage(grids, rgb, None, 0)
    expected = NetworkSource(str(tmp_path / "tiny.pt"), (128, 128))(images, grids)
    np.testing.assert_allclose(maps, expected, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(stage(grids, bgr, None, 0), maps, rtol=1e-4, atol=1e-5)
    spent = dict(stage.seconds)
    deep = array_to_image(np.zeros((8, 8), np.uint16), "mono16")
    with pytest.raises(MvposeError, match="/cam_2/sync/image_raw: a detector needs an 8-bit image"):
        stage(grids, rgb[:2] + [(deep, "/cam_2/sync/image_raw")] + rgb[3:], None, 0)
    assert stage.seconds == spent  # a set that fails adds no time
