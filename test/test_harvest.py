"""Pseudo labels by multi-view agreement (``mvpose harvest``) with the committed trained checkpoint, and a
fusion training run on them."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.fusion.checkpoints import load_checkpoint
from mvpose_ros.core.fusion.inputs import CropSpec
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_reader import BagReader
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, place_occluders, write_synthetic_bag
from mvpose_ros.training.dataset import MultiViewDataset
from mvpose_ros.training.harvest import backbone_heatmaps, harvest_bag, load_labels, save_labels
from mvpose_ros.training.train import train, validate_config

REPO = Path(__file__).resolve().parents[1]
CHECKPOINT = REPO / "mvpose_ros" / "data" / "models" / "fusion_small_h36m.pt"
THRESHOLD = 20.0  # image px; the person box is about 500 px, so 1.25 heatmap px
MIN_VIEWS, MIN_PEAK = 3, 0.4


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    rig = load_shipped_rig("h36m_S9")
    motion = load_motion("builtin")
    scene = SyntheticScene(rig, motion, place_occluders(4, motion, rig, seed=3))
    path = tmp_path_factory.mktemp("harvest") / "rig.bag"
    write_synthetic_bag(path, scene, num_frames=4, stride=40, start=150)
    return path


@pytest.fixture(scope="module")
def harvested(bag):
    if not CHECKPOINT.is_file():
        pytest.fail(f"committed checkpoint {CHECKPOINT} is missing (bench/train_small_model.py makes it)")
    return harvest_bag(bag, backbone_heatmaps(load_checkpoint(CHECKPOINT)), CropSpec(128, 32), THRESHOLD, MIN_VIEWS,
                       min_peak=MIN_PEAK)


def test_kept_labels_agree_with_the_true_2d(bag, harvested):
    with BagReader(bag) as reader:
        truth = np.stack([f.keypoints_2d for f in reader.frames()])  # (F, V, J, 2)
    assert harvested.keypoints_2d.shape == truth.shape == (4, 4, 17, 2)
    kept = harvested.weights > 0
    share = harvested.rejected_share
    print(f"rejected share {share:.3f}")
    assert 0.0 < share < 0.9 and kept.sum() > 40
    error = np.linalg.norm(harvested.keypoints_2d - truth, axis=-1)
    assert np.mean(error[kept] < THRESHOLD) > 0.9
    assert np.median(error[kept]) < THRESHOLD / 2
    # The filter is what makes them right: the raw detections are wrong far more often.
    raw = np.linalg.norm(harvested.detections_2d - truth, axis=-1)
    assert np.mean(raw > THRESHOLD) > 2 * np.mean(error[kept] > THRESHOLD)


def test_labels_roundtrip_and_train_the_fusion_on_them(tmp_path, bag, harvested):
    path = save_labels(tmp_path / "labels.npz", harvested)
    table = load_labels(path)
    assert np.array_equal(table["weights"], harvested.weights)
    data = MultiViewDataset.from_bag(bag, CropSpec(64, 16), labels=path)
    assert len(data) == 4 and np.array_equal(data.weights > 0, harvested.weights > 0)
    cfg = validate_config({
        "output_dir": str(tmp_path / "run"), "threads": 1,
        "data": {"source": "bag", "bags": [str(bag)], "labels": [str(path)], "input_size": 64, "heatmap_size": 16},
        "model": {"backbone": {"depth": 18, "base_width": 8, "deconv_filters": 16},
                  "fusion": {"kind": "epipolar_band", "sigma": 0.8, "max_sigma": 1.0, "cutoff": 2.0}},
        "optim": {"epochs": 1, "batch_size": 2},
    })
    result = train(cfg, progress=False)  # builds the same dataset from the config (bag + labels)
    assert result.steps == 2 and np.isfinite(result.final_loss)


def test_label_file_errors(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, stamps_ns=np.zeros(2, dtype=np.int64))
    with pytest.raises(MvposeError, match="missing fields"):
        load_labels(bad)
    with pytest.raises(MvposeError, match="not found"):
        load_labels(tmp_path / "none.npz")


def test_cli_harvest(tmp_path, bag):
    out = tmp_path / "cli.npz"
    assert main(["harvest", "--bag", str(bag), "--checkpoint", str(CHECKPOINT), "--out", str(out),
                 "--max-frames", "2", "--threshold-px", "25"]) == 0
    assert load_labels(out)["weights"].shape == (2, 4, 17)
    proc = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "harvest", "--bag", str(bag), "--checkpoint",
                           str(tmp_path / "missing.pt"), "--out", str(out)], capture_output=True, text=True,
                          cwd=REPO, timeout=180)
    assert proc.returncode == 2 and "missing.pt" in proc.stderr
