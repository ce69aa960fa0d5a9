"""Cross-view heatmap fusion (Qiu et al., ICCV 2019) and its SimpleBaselines pose-ResNet backbone.

Modules: ``backbone`` (pose ResNet), ``fusion_layer`` (learned dense / sparse fusion),
``epipolar`` (epipolar geometry of heatmap grids), ``geometric`` (training-free and
geometry-conditioned fusion), ``model`` (backbone + fusion, loss, building from configs),
``checkpoints`` (project format, official import). Heatmaps are (B, V, J, h, w) throughout.
"""

from mvpose_ros.core.fusion.backbone import BackboneConfig, PoseResNet
from mvpose_ros.core.fusion.checkpoints import import_official, load_checkpoint, save_checkpoint
from mvpose_ros.core.fusion.fusion_layer import CrossViewFusion, SparseCrossViewFusion, ViewCombination, view_pairs
from mvpose_ros.core.fusion.geometric import EpipolarBandFusion, EpipolarFusion
from mvpose_ros.core.fusion.model import MultiViewPoseNet, build_model, joints_mse_loss, multiview_loss

__all__ = [
    "BackboneConfig",
    "PoseResNet",
    "CrossViewFusion",
    "SparseCrossViewFusion",
    "ViewCombination",
    "view_pairs",
    "EpipolarFusion",
    "EpipolarBandFusion",
    "MultiViewPoseNet",
    "build_model",
    "joints_mse_loss",
    "multiview_loss",
    "save_checkpoint",
    "load_checkpoint",
    "import_official",
]
