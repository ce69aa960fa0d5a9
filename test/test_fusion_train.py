"""Training the fusion network: the multi-view dataset, config validation, the loop, resume, the CLI,
and the committed small checkpoint (a real trained network)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from mvpose_ros.cli import main
from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.fusion.checkpoints import load_checkpoint
from mvpose_ros.core.fusion.inputs import CropSpec, person_boxes
from mvpose_ros.core.heatmaps.maps import apply_affine, argmax_subpixel, invert_affine
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, place_occluders
from mvpose_ros.training.dataset import MultiViewDataset
from mvpose_ros.training.train import forward_groups, load_train_config, train, validate_config

REPO = Path(__file__).resolve().parents[1]
CHECKPOINT = REPO / "mvpose_ros" / "data" / "models" / "fusion_small_h36m.pt"
TINY = {"depth": 18, "base_width": 8, "deconv_filters": 16, "num_joints": 17}
SPEC = CropSpec(input_size=64, heatmap_size=16, sigma=1.0)


@pytest.fixture(scope="module")
def scene():
    rig = load_shipped_rig("h36m_S9")
    motion = load_motion("builtin")
    return SyntheticScene(rig, motion, place_occluders(4, motion, rig, seed=1))


@pytest.fixture(scope="module")
def tiny_data(scene):
    return MultiViewDataset.from_scene(scene, [0, 40, 80, 120], SPEC)


def tiny_config(tmp_path, fusion, **optim):
    return validate_config({
        "output_dir": str(tmp_path / "run"), "threads": 1, "log_every": 1,
        "data": {"source": "synthetic", "motions": ["builtin"], "frames_per_motion": 3, "stride": 60,
                 "input_size": 64, "heatmap_size": 16},
        "model": {"backbone": TINY, "fusion": fusion},
        "optim": {"epochs": 1, "batch_size": 2, "max_steps_per_epoch": 1, **optim},
    })


def test_dataset_targets_sit_on_the_projected_joints(scene, tiny_data):
    item = tiny_data[1]
    assert item["images"].shape == (4, 3, 64, 64) and item["target"].shape == (4, 17, 16, 16)
    uv_true = scene.ground_truth(np.array([40]))[1][0]  # (V, J, 2) image px
    peaks, _ = argmax_subpixel(item["target"].numpy())
    back = apply_affine(invert_affine(tiny_data.heatmap_affines[1]), peaks)  # heatmap -> image px
    w = item["target_weight"].numpy() > 0
    assert w.mean() > 0.9
    scale = tiny_data.heatmap_affines[1][:, 0, 0]  # heatmap px per image px
    err = np.linalg.norm(back - uv_true, axis=-1) * scale[:, None]
    assert np.nanmax(np.where(w, err, 0)) < 0.05  # heatmap px
    # The heatmap-grid camera projects the 3D joints onto the targets' grid.
    cams = tiny_data.heatmap_cameras(1)
    proj = cams[2].project(scene.motion.joints[40])
    assert np.allclose(proj, apply_affine(tiny_data.heatmap_affines[1][2], uv_true[2]), atol=1e-6)


def test_dataset_keeps_occluded_joints_labelled_and_flags_them(scene):
    data = MultiViewDataset.from_scene(scene, np.arange(0, 500, 25), SPEC, occluded_weight=0.0)
    hidden = ~data.visibility
    assert hidden.any(), "the placed occluders hide some joints"
    assert np.all(data.weights[hidden] == 0) and np.all(data.weights[~hidden] == 1)


def test_person_boxes_and_errors():
    uv = np.array([[[10.0, 20.0], [30.0, 60.0], [np.nan, np.nan]]])
    c, s = person_boxes(uv, margin=1.5, min_side=1.0)
    assert np.allclose(c, [[20, 40]]) and np.allclose(s, [60.0])
    with pytest.raises(MvposeError, match="no finite"):
        person_boxes(np.full((1, 3, 2), np.nan))


def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(MvposeError, match="optim.lrr"):
        validate_config({"data": {"motions": ["builtin"]}, "optim": {"lrr": 1}})
    with pytest.raises(MvposeError, match="model.fusion.kind"):
        validate_config({"data": {"motions": ["builtin"]}, "model": {"fusion": {"kind": "magic"}}})
    with pytest.raises(MvposeError, match="data.motions"):
        validate_config({})
    with pytest.raises(MvposeError, match="optim.batch_size"):
        validate_config({"data": {"motions": ["builtin"]}, "optim": {"batch_size": 0}})
    cfg = validate_config({"data": {"motions": ["builtin"]}})
    assert cfg["optim"]["lr"] == 1e-3 and cfg["optim"]["epochs"] == 30 and cfg["optim"]["lr_steps"] == [20, 25]
    bad = tmp_path / "bad.yaml"
    bad.write_text("data: [unclosed\n")
    with pytest.raises(MvposeError, match="bad.yaml"):
        load_train_config(bad)


@pytest.mark.parametrize("fusion", [
    {"kind": "none"},
    {"kind": "dense", "combination": "learned"},
    {"kind": "sparse", "band_px": 1.0},
    {"kind": "epipolar", "reduce": "max"},
    {"kind": "epipolar_band", "sigma": 0.8, "max_sigma": 1.0, "cutoff": 2.0},
])
def test_every_fusion_kind_trains_one_step_and_reloads(tmp_path, tiny_data, fusion):
    cfg = tiny_config(tmp_path, fusion)
    result = train(cfg, dataset=tiny_data, progress=False)
    assert result.steps == 1 and np.isfinite(result.final_loss)
    out = Path(cfg["output_dir"])
    records = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert records[0]["step"] == 1 and np.isfinite(records[0]["loss"])
    model = load_checkpoint(out / "model.pt")
    batch = tiny_data[0]
    with torch.no_grad():
        before, after = forward_groups(model, batch["images"][None], batch["index"][None], tiny_data)
    assert before.shape == after.shape == (1, 4, 17, 16, 16)
    if fusion["kind"] != "none":
        assert not torch.equal(before, after)


def test_training_lowers_the_loss_and_resumes(tmp_path, tiny_data):
    cfg = tiny_config(tmp_path, {"kind": "none"}, epochs=6, max_steps_per_epoch=2, lr_steps=[4], lr=3e-3)
    train(cfg, dataset=tiny_data, progress=False)
    log = [json.loads(x) for x in (Path(cfg["output_dir"]) / "log.jsonl").read_text().splitlines()]
    epochs = [r["epoch_loss"] for r in log if "epoch_loss" in r]
    assert len(epochs) == 6 and epochs[-1] < epochs[0]
    assert [r["lr"] for r in log if "lr" in r][-1] == pytest.approx(3e-4)
    cfg2 = dict(cfg, optim=dict(cfg["optim"], epochs=7))
    resumed = train(cfg2, resume=True, dataset=tiny_data, progress=False)
    assert resumed.epochs == 1 and resumed.steps == 14


def test_cli_train_runs_a_config(tmp_path):
    config = tmp_path / "train.yaml"
    config.write_text(yaml.safe_dump({
        "output_dir": str(tmp_path / "out"), "threads": 1,
        "data": {"motions": ["builtin"], "frames_per_motion": 2, "stride": 100, "input_size": 64, "heatmap_size": 16},
        "model": {"backbone": TINY, "fusion": {"kind": "epipolar", "reduce": "sum"}},
        "optim": {"epochs": 1, "batch_size": 2},
    }))
    assert main(["train", "--config", str(config), "--quiet"]) == 0
    assert (tmp_path / "out" / "model.pt").is_file() and (tmp_path / "out" / "config.yaml").is_file()
    config.write_text("optim: {epochs: -1}\ndata: {motions: [builtin]}\n")
    proc = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "train", "--config", str(config)],
                          capture_output=True, text=True, cwd=REPO, timeout=180)
    assert proc.returncode == 2 and "optim.epochs" in proc.stderr


def test_two_process_ddp_on_cpu(tmp_path):
    """torchrun with 2 gloo processes: the data is split between ranks and rank 0 writes the outputs."""
    torchrun = Path(sys.executable).with_name("torchrun")
    if not torchrun.is_file():
        pytest.skip(f"{torchrun} is not installed")
    config = tmp_path / "ddp.yaml"
    config.write_text(yaml.safe_dump({
        "output_dir": str(tmp_path / "out"), "threads": 1, "log_every": 1,
        "data": {"motions": ["builtin"], "frames_per_motion": 4, "stride": 50, "input_size": 64, "heatmap_size": 16},
        "model": {"backbone": TINY, "fusion": {"kind": "dense", "combination": "learned"}},
        "optim": {"epochs": 1, "batch_size": 1},
    }))
    proc = subprocess.run([str(torchrun), "--nproc_per_node", "2", "-m", "mvpose_ros.cli", "train", "--config",
                           str(config), "--quiet"], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    log = [json.loads(x) for x in (tmp_path / "out" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log if "loss" in r] == [1, 2]  # 4 groups, 2 ranks, batch 1
    assert proc.stderr.count("trained 2 steps") == 1
    load_checkpoint(tmp_path / "out" / "model.pt")


def test_committed_checkpoint_finds_the_joints(scene):
    if not CHECKPOINT.is_file():
        pytest.fail(f"committed checkpoint {CHECKPOINT} is missing (bench/train_small_model.py makes it)")
    assert CHECKPOINT.stat().st_size < 5_000_000
    model = load_checkpoint(CHECKPOINT)
    spec = CropSpec(input_size=128, heatmap_size=32)
    data = MultiViewDataset.from_scene(scene, [210, 330], spec)
    with torch.no_grad():
        heatmaps = model.backbone(torch.stack([data[i]["images"] for i in range(2)]).flatten(0, 1)).numpy()
    uv, _ = argmax_subpixel(heatmaps.reshape(2, 4, 17, 32, 32))
    truth = data.heatmap_keypoints(np.arange(2))
    err = np.linalg.norm(uv - truth, axis=-1)[data.visibility]
    assert np.median(err) < 1.5  # heatmap px (32 px grid over the person box)
    assert np.mean(err < 3.0) > 0.8
