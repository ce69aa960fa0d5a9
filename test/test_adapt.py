"""`mvpose adapt`: pseudo labels of a rendered recording, a dense fusion layer fitted on them, the checkpoint."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.fusion.checkpoints import load_checkpoint
from mvpose_ros.core.fusion.fusion_layer import CrossViewFusion, SparseCrossViewFusion
from mvpose_ros.core.fusion.region_fusion import RegionCrossViewFusion
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, place_occluders, write_synthetic_bag
from mvpose_ros.training.adapt import adapt_rig, labels_path
from mvpose_ros.training.fusion_fit import fit_fusion, softmax_heatmap_loss
from mvpose_ros.training.harvest import load_labels

REPO = Path(__file__).resolve().parents[1]
CHECKPOINT = REPO / "mvpose_ros" / "data" / "models" / "fusion_small_h36m.pt"


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    rig = load_shipped_rig("h36m_S9")
    motion = load_motion("builtin")
    scene = SyntheticScene(rig, motion, place_occluders(4, motion, rig, seed=5))
    path = tmp_path_factory.mktemp("adapt") / "rig.bag"
    write_synthetic_bag(path, scene, num_frames=6, stride=30, start=100)
    return path


@pytest.mark.parametrize("layer", ["region", "dense"])
def test_adapt_writes_a_fusion_fitted_to_the_pseudo_labels(tmp_path, bag, layer):
    torch.set_num_threads(1)
    out = tmp_path / "adapted.pt"
    result = adapt_rig(bag, out, CHECKPOINT, boxes="keypoints", frame_stride=2, steps=30, batch=2, lr=1e-3,
                       layer=layer, grid=24)
    assert result.frames_labelled == 3 and result.frames_trained == 3 and np.isfinite(result.final_loss)
    labels = load_labels(labels_path(out))
    assert labels["weights"].shape == (3, 4, 17) and 0 < labels["weights"].mean() <= 1
    model = load_checkpoint(out)
    if layer == "dense":
        assert isinstance(model.fusion, CrossViewFusion) and model.fusion.weight.shape == (12, 1024, 1024)
        mix = model.fusion.combination.mix.detach()
    else:
        assert isinstance(model.fusion, RegionCrossViewFusion) and isinstance(model.fusion.inner, SparseCrossViewFusion)
        assert model.fusion.inner.heatmap_size == (24, 24)
        mix = model.fusion.inner.combination.mix.detach()
    # The backbone is the starting one; the fusion moved away from its Sum start.
    start = load_checkpoint(CHECKPOINT)
    for name, value in start.backbone.state_dict().items():
        assert torch.equal(value.float(), model.backbone.state_dict()[name].float()), name
    assert not torch.allclose(mix, torch.tensor([[0.4, 0.2, 0.2, 0.2]] * 4))


def test_fit_lowers_the_loss_and_checks_its_arguments():
    torch.manual_seed(0)
    layer = CrossViewFusion(2, (4, 4), combination="learned", init="uniform")
    maps = torch.rand(6, 2, 3, 4, 4)
    targets = torch.rand(6, 2, 3, 4, 4)
    weights = torch.ones(6, 2, 3)
    fit = fit_fusion(layer, maps, targets, weights, steps=80, lr=1e-2, batch=3, log_every=10)
    assert fit.steps == 80 and fit.losses[-1] < 0.5 * fit.losses[0]
    soft = fit_fusion(layer, maps, targets, weights, steps=5, lr=1e-3, batch=2, loss="softmax")
    assert np.isfinite(soft.losses).all()
    with pytest.raises(MvposeError, match="loss"):
        fit_fusion(layer, maps, targets, weights, steps=1, lr=1e-3, loss="l1")
    with pytest.raises(MvposeError, match="steps"):
        fit_fusion(layer, maps, targets, weights, steps=0, lr=1e-3)
    with pytest.raises(MvposeError, match="do not match"):
        softmax_heatmap_loss(maps, targets[:, :1], weights)


def test_softmax_loss_prefers_the_right_peak():
    target = torch.zeros(1, 1, 5, 5)
    target[0, 0, 2, 2] = 1.0
    right, wrong = torch.zeros(1, 1, 5, 5), torch.zeros(1, 1, 5, 5)
    right[0, 0, 2, 2], wrong[0, 0, 0, 4] = 1.0, 1.0
    w = torch.ones(1, 1)
    assert softmax_heatmap_loss(right, target, w) < softmax_heatmap_loss(wrong, target, w)


def test_cli_adapt(tmp_path, bag):
    out = tmp_path / "cli.pt"
    assert main(["adapt", "--bag", str(bag), "--out", str(out), "--checkpoint", str(CHECKPOINT), "--boxes",
                 "keypoints", "--max-frames", "2", "--steps", "3", "--threads", "1"]) == 0
    assert out.is_file() and labels_path(out).is_file()
    proc = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "adapt", "--bag", str(tmp_path / "none.bag"),
                           "--out", str(tmp_path / "x.pt")], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 2 and "none.bag" in proc.stderr

