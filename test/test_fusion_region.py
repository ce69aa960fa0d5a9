"""Dense fusion on fixed region grids: exact where crop and region coincide, stable under moving crops."""

import numpy as np
import pytest
import torch

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.fusion.fusion_layer import CrossViewFusion
from mvpose_ros.core.fusion.region_fusion import RegionCrossViewFusion, region_affines_from_crops
from mvpose_ros.core.heatmaps.maps import crop_affine
from mvpose_ros.errors import MvposeError

H = 8  # heatmap side


@pytest.fixture(scope="module")
def rig():
    return load_shipped_rig("h36m_S9")


def _centres(rig):
    return np.array([[cam.width / 2, cam.height / 2] for cam in rig])


def test_equals_the_crop_layer_when_crop_and_region_coincide(rig):
    regions = crop_affine(_centres(rig), 600.0, (H, H))  # (V, 2, 3) image -> grid px
    region = RegionCrossViewFusion.from_geometry(list(rig), regions, H, H)
    crop_cams = [cam.with_affine(A, H, H) for cam, A in zip(rig, regions)]
    plain = CrossViewFusion.from_geometry(crop_cams, "sum")
    x = torch.rand(2, 4, 3, H, H)
    fused = region(x, np.broadcast_to(regions, (2, 4, 2, 3)))
    assert torch.allclose(fused, plain(x), atol=1e-5)


def test_a_shifted_crop_sees_the_same_region_map(rig):
    """Moving a crop by whole pixels inside the region leaves the warped evidence where the image puts it."""
    centres = _centres(rig)
    regions = region_affines_from_crops(crop_affine(centres, 400.0, (H, H))[None], H, 2 * H, margin=2.0)
    layer = RegionCrossViewFusion.from_geometry(list(rig), regions, H, 2 * H, self_weight=0.0)
    crops = crop_affine(centres, 400.0, (H, H))[None]
    shifted = crop_affine(centres + [50.0, 0.0], 400.0, (H, H))[None]  # 1 heatmap px = 50 image px
    x = torch.zeros(1, 4, 1, H, H)
    x[0, 1:, 0, 4, 4] = 1.0  # the other views see a peak; view 0's own map is empty
    with torch.no_grad():
        a = layer(x, crops)[0, 0, 0]
    shifted_crops = crops.copy()
    shifted_crops[0, 0] = shifted[0, 0]
    with torch.no_grad():
        b = layer(x, shifted_crops)[0, 0, 0]
    assert a.max() > 0 and b.max() > 0
    # Image-space content: view 0's map of the shifted crop is the first one moved one pixel left.
    assert torch.allclose(b[:, 1:-2], a[:, 2:-1], atol=0.15 * float(a.max()))


def test_gradients_reach_the_region_matrices_and_errors_name_the_shape(rig):
    regions = crop_affine(_centres(rig), 600.0, (H, H))
    layer = RegionCrossViewFusion.from_geometry(list(rig), regions, H, H, combination="learned")
    x = torch.rand(1, 4, 2, H, H)
    layer(x, regions[None]).sum().backward()
    assert layer.inner.weight.grad is not None and layer.inner.weight.grad.abs().sum() > 0
    with pytest.raises(MvposeError, match=r"\(1, 4, 2, 3\)"):
        layer(x, regions)
    with pytest.raises(MvposeError, match="region affines"):
        RegionCrossViewFusion(layer.inner, regions[:2], H)


@pytest.mark.parametrize("band_px", [None, 1.5])
def test_checkpoint_roundtrip_dense_and_sparse(tmp_path, rig, band_px):
    from mvpose_ros.core.fusion.backbone import BackboneConfig, PoseResNet
    from mvpose_ros.core.fusion.checkpoints import load_checkpoint, save_checkpoint
    from mvpose_ros.core.fusion.model import MultiViewPoseNet

    regions = crop_affine(_centres(rig), 600.0, (H, H))
    fusion = RegionCrossViewFusion.from_geometry(list(rig), regions, H, H, band_px, combination="learned")
    with torch.no_grad():
        fusion.inner.combination.mix.mul_(1.5)
    backbone = PoseResNet(BackboneConfig(depth=18, base_width=8, deconv_filters=8, num_joints=2, deconv_layers=2))
    model = MultiViewPoseNet(backbone, fusion).eval()
    save_checkpoint(tmp_path / "m.pt", model)
    back = load_checkpoint(tmp_path / "m.pt").eval()
    images = torch.rand(1, 4, 3, 8 * H, 8 * H)
    affines = regions[None]
    with torch.no_grad():
        assert torch.allclose(model(images, affines)[1], back(images, affines)[1], atol=1e-6)
    with pytest.raises(MvposeError, match="heatmap affine"):
        back(images)
