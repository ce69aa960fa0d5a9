"""Train the small committed fusion checkpoint on CPU (reproduces ``mvpose_ros/data/models/``).

    nice -n 10 .venv/bin/python bench/train_small_model.py [--work DIR] [--steps N]

Data: multi-view crops rendered from the shared motion clips (H36M S1 posing, S11 sitting, CMU 131_01,
three Bandai clips; ``h36m_S11_walking_1`` is held out for ``bench/eval_fusion_jdr.py``) through the real
Human3.6M cameras (shipped rig ``h36m_S9``), with 4 pillar occluders per clip hiding joints in some views.
Three stages, all with ``mvpose_ros.training.train.train``:

1. the single-view backbone (ResNet-18, base width 16, 128 px in, 32 px heatmaps), Adam 1e-3,
   lr x 0.1 for the last epoch (the paper's recipe scaled down to a few minutes);
2. the geometry-conditioned band fusion (``epipolar_band``: sigma, scale, distance profile) on the
   frozen backbone, before + after loss -> the committed checkpoint (fp16 weights);
3. the learned dense fusion (paper's layer, started from the epipolar Sum operator of the mean crop
   cameras) on the frozen backbone -> ``DIR/dense/model.pt`` (48 MB, not committed).

Writes ``bench/results/fusion_train.json`` (times, sizes, losses).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

from mvpose_ros.core.fusion.checkpoints import read_checkpoint
from mvpose_ros.core.fusion.inputs import CropSpec
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, place_occluders, resolve_rig
from mvpose_ros.training.dataset import MultiViewDataset
from mvpose_ros.training.train import train, validate_config

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "mocap"
TRAIN_CLIPS = ("h36m_S1_posing_1", "h36m_S11_sitting_1", "cmu_131_01", "bandai_dataset-1_kick_normal_001",
               "bandai_dataset-2_run_normal_001", "bandai_dataset-2_wave-right-hand_normal_001")
CHECKPOINT = ROOT / "mvpose_ros" / "data" / "models" / "fusion_small_h36m.pt"
BACKBONE = {"depth": 18, "base_width": 16, "deconv_filters": 32, "num_joints": 17}
SPEC = CropSpec(input_size=128, heatmap_size=32, sigma=1.0, margin=1.25)
GROUPS_PER_CLIP = 120


def training_groups(seed: int = 0) -> MultiViewDataset:
    """About GROUPS_PER_CLIP rendered 4-view groups per training clip, spread over the clip."""
    rig = resolve_rig("h36m:S9")
    parts = []
    for k, name in enumerate(TRAIN_CLIPS):
        motion = load_motion(SHARED / f"{name}.npz")
        scene = SyntheticScene(rig, motion, place_occluders(4, motion, rig, seed=seed + k))
        stride = max(1, motion.num_frames // GROUPS_PER_CLIP)
        parts.append(MultiViewDataset.from_scene(scene, scene.frame_indices(GROUPS_PER_CLIP, stride), SPEC))
    return MultiViewDataset.concat(parts)


def stage_config(out: Path, fusion: dict, epochs: int, steps: int, lr: float, lr_steps: list, batch: int,
                 init: str | None) -> dict:
    return validate_config({
        "output_dir": str(out), "seed": 0, "threads": 2, "log_every": 20,
        "data": {"source": "synthetic", "motions": ["(in memory)"], "input_size": SPEC.input_size,
                 "heatmap_size": SPEC.heatmap_size, "sigma": SPEC.sigma, "margin": SPEC.margin},
        "model": {"backbone": BACKBONE, "fusion": fusion, "init_checkpoint": init, "freeze_backbone": init is not None},
        "optim": {"lr": lr, "epochs": epochs, "lr_steps": lr_steps, "batch_size": batch, "max_steps_per_epoch": steps},
    })


def save_fp16(src: Path, dst: Path) -> None:
    """Copy a project checkpoint with floating-point tensors in fp16 (loads back into fp32 models)."""
    payload = read_checkpoint(src)
    payload["state_dict"] = {k: (v.half() if v.is_floating_point() else v) for k, v in payload["state_dict"].items()}
    payload["meta"] = {**payload.get("meta", {}), "stored_dtype": "float16"}
    dst.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, dst)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", default="/tmp/mvpose_fusion_train", help="folder for the stage outputs")
    parser.add_argument("--steps", type=int, default=300, help="backbone steps per epoch (3 epochs)")
    args = parser.parse_args()
    torch.set_num_threads(2)
    work = Path(args.work)
    t0 = time.perf_counter()
    data = training_groups()
    t_data = time.perf_counter() - t0
    print(f"rendered {len(data)} groups x {data.num_views} views in {t_data:.0f} s", flush=True)
    r1 = train(stage_config(work / "backbone", {"kind": "none"}, 3, args.steps, 1e-3, [2], 2, None), dataset=data)
    band = {"kind": "epipolar_band", "sigma": 1.0, "max_sigma": 1.5, "cutoff": 2.0, "profile_bins": 4}
    r2 = train(stage_config(work / "band", band, 1, 60, 2e-2, [], 1, str(work / "backbone" / "model.pt")),
               dataset=data)
    save_fp16(work / "band" / "model.pt", CHECKPOINT)
    dense = {"kind": "dense", "init": "geometry", "combination": "learned", "reduce": "sum"}
    r3 = train(stage_config(work / "dense", dense, 1, 100, 1e-4, [], 2, str(work / "backbone" / "model.pt")),
               dataset=data)
    band_cfg = read_checkpoint(CHECKPOINT)["config"]["fusion"]
    result = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"), "machine": platform.node(),
        "cpu_count": __import__("os").cpu_count(), "threads": 2, "python": platform.python_version(),
        "numpy": np.__version__, "torch": torch.__version__,
        "train_clips": list(TRAIN_CLIPS), "rig": "h36m_S9", "groups": len(data), "views": data.num_views,
        "backbone": BACKBONE, "crop": {"input_px": SPEC.input_size, "heatmap_px": SPEC.heatmap_size},
        "render_s": round(t_data, 1),
        "stages": {name: {"steps": r.steps, "seconds": round(r.seconds, 1), "final_loss": r.final_loss}
                   for name, r in (("backbone", r1), ("band", r2), ("dense", r3))},
        "total_s": round(time.perf_counter() - t0, 1),
        "checkpoint": str(CHECKPOINT.relative_to(ROOT)), "checkpoint_bytes": CHECKPOINT.stat().st_size,
        "band_learned": {k: band_cfg[k] for k in ("sigma", "scale")},
    }
    out = ROOT / "bench" / "results" / "fusion_train.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
