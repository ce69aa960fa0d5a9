"""SimpleBaselines pose ResNet: output sizes, official parameter names, initialization, config errors."""

import pytest
import torch

from mvpose_ros.core.fusion.backbone import BackboneConfig, PoseResNet
from mvpose_ros.errors import MvposeError


@pytest.mark.parametrize("size", [256, 320])
def test_heatmaps_are_a_quarter_of_the_input(size):
    torch.manual_seed(0)
    net = PoseResNet(BackboneConfig(depth=18, num_joints=20, base_width=8, deconv_filters=16)).eval()
    with torch.no_grad():
        out = net(torch.randn(1, 3, size, size))
    assert out.shape == (1, 20, size // 4, size // 4)


def test_small_cpu_model_128_in_32_out_and_configurable_head():
    torch.manual_seed(0)
    cfg = BackboneConfig(depth=18, num_joints=17, base_width=16, deconv_filters=32)
    assert cfg.stride == 4
    with torch.no_grad():
        assert PoseResNet(cfg).eval()(torch.randn(2, 3, 128, 128)).shape == (2, 17, 32, 32)
        two = BackboneConfig(depth=18, base_width=8, deconv_layers=2, deconv_filters=16, deconv_kernel=3)
        assert two.stride == 8
        assert PoseResNet(two).eval()(torch.randn(1, 3, 128, 96)).shape == (1, 17, 16, 12)


def test_resnet50_shapes_match_the_standard_architecture():
    state = PoseResNet(BackboneConfig(depth=50, num_joints=20)).state_dict()
    assert state["conv1.weight"].shape == (64, 3, 7, 7)
    assert state["layer4.2.conv3.weight"].shape == (2048, 512, 1, 1)
    assert state["layer2.0.downsample.0.weight"].shape == (512, 256, 1, 1)
    assert state["deconv_layers.0.weight"].shape == (2048, 256, 4, 4)
    assert state["final_layer.weight"].shape == (20, 256, 1, 1)
    params = sum(v.numel() for k, v in state.items() if "running" not in k and "num_batches" not in k)
    assert 33e6 < params < 35e6  # ResNet-50 body (23.5 M) + deconv head (10.5 M)


def test_head_initialized_as_simplebaselines():
    torch.manual_seed(0)
    net = PoseResNet(BackboneConfig(depth=18, base_width=16, deconv_filters=64))
    for i in (0, 3, 6):
        assert abs(net.deconv_layers[i].weight.std().item() - 0.001) < 2e-4
    assert abs(net.final_layer.weight.std().item() - 0.001) < 3e-4
    assert torch.all(net.final_layer.bias == 0)
    assert net.deconv_layers[0].bias is None


@pytest.mark.parametrize("field,value", [("depth", 20), ("deconv_kernel", 5), ("final_kernel", 2),
                                         ("num_joints", 0)])
def test_bad_config_names_the_field(field, value):
    with pytest.raises(MvposeError, match=field):
        BackboneConfig(**{field: value})


def test_config_round_trip_and_unknown_field():
    cfg = BackboneConfig(depth=101, num_joints=20)
    assert BackboneConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(MvposeError, match="widht"):
        BackboneConfig.from_dict({"widht": 3}, "my.yaml")
