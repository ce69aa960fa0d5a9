"""Multi-view model wrapper and the weighted heatmap loss."""

import pytest
import torch

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.fusion.backbone import BackboneConfig
from mvpose_ros.core.fusion.model import build_model, joints_mse_loss, multiview_loss
from mvpose_ros.errors import MvposeError

TINY = {"depth": 18, "num_joints": 5, "base_width": 8, "deconv_filters": 16}


@pytest.mark.parametrize("V", [2, 3, 4])
def test_multiview_forward_shapes(V):
    torch.manual_seed(0)
    model = build_model({"backbone": TINY, "fusion": {"kind": "dense", "num_views": V, "heatmap_size": [16, 16],
                                                      "init": "normal"}})
    before, after = model(torch.randn(2, V, 3, 64, 64))
    assert before.shape == after.shape == (2, V, 5, 16, 16)
    assert not torch.allclose(before, after)


def test_backbone_runs_once_per_view_with_shared_weights():
    torch.manual_seed(0)
    model = build_model({"backbone": TINY, "fusion": None}).eval()
    images = torch.randn(1, 3, 3, 64, 64)
    before, after = model(images)
    assert after is before
    with torch.no_grad():
        single = model.backbone(images[0, 2:3])
    assert torch.allclose(before[0, 2], single[0], atol=1e-6)


def test_geometric_fusion_model_takes_cameras():
    cams = [c.scaled(16 / c.width, 16 / c.height) for c in load_shipped_rig("h36m_S9")]
    model = build_model({"backbone": TINY, "fusion": {"kind": "epipolar", "num_views": 4, "heatmap_size": [16, 16]}},
                        cameras=cams)
    before, after = model(torch.randn(1, 4, 3, 64, 64))
    assert after.shape == before.shape


def test_loss_matches_hand_computation_and_ignores_unlabelled_joints():
    pred = torch.zeros(1, 2, 2, 1, 2)
    target = torch.tensor([[[[[1.0, 0.0]], [[float("nan"), 5.0]]], [[[0.0, 2.0]], [[3.0, 3.0]]]]])
    weight = torch.tensor([[[1.0, 0.0], [0.5, 1.0]]])
    # elements: view 0 joint 0: (1, 0) w1 -> 1; joint 1 weight 0 -> 0 (NaN ignored);
    # view 1 joint 0: (0, 2) w.5 -> 1; joint 1: (3, 3) w1 -> 18. Mean over 8 elements.
    loss = joints_mse_loss(pred, target, weight)
    assert loss.item() == pytest.approx(20.0 / 8)
    assert multiview_loss(pred, pred + 1, target, weight).item() > loss.item()
    with pytest.raises(MvposeError, match="weights"):
        joints_mse_loss(pred, target, weight[..., :1])


def test_gradients_reach_the_backbone_through_the_fusion_layer():
    torch.manual_seed(0)
    model = build_model({"backbone": TINY, "fusion": {"kind": "dense", "num_views": 2, "heatmap_size": [16, 16],
                                                      "init": "normal"}})
    before, after = model(torch.randn(2, 2, 3, 64, 64))
    target = torch.rand_like(before)
    multiview_loss(before, after, target, torch.ones(2, 2, 5)).backward()
    assert model.fusion.weight.grad.abs().sum() > 0
    assert model.backbone.conv1.weight.grad.abs().sum() > 0


def test_bad_configs_and_inputs():
    with pytest.raises(MvposeError, match="kind"):
        build_model({"backbone": TINY, "fusion": {"kind": "attention"}})
    with pytest.raises(MvposeError, match="bad fusion fields"):
        build_model({"backbone": TINY, "fusion": {"kind": "dense", "num_views": 2, "heatmap_size": [4, 4],
                                                  "colour": 1}})
    with pytest.raises(MvposeError, match="backbone"):
        build_model({"fusion": None})
    model = build_model({"backbone": BackboneConfig(**TINY).to_dict(), "fusion": None})
    with pytest.raises(MvposeError, match=r"\(B, V, 3, H, W\)"):
        model(torch.zeros(2, 3, 64, 64))
