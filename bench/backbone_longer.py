"""Issue 18: is the shipped backbone's left/right leg swapping underfitting? Train it longer and compare.

    nice -n 10 .venv/bin/python bench/backbone_longer.py train [--out DIR] [--epochs 30] [--batch 8]
    nice -n 10 .venv/bin/python bench/backbone_longer.py band --candidate DIR/model.pt --dst CANDIDATE.pt
    nice -n 10 .venv/bin/python bench/backbone_longer.py eval --candidate DIR/model.pt [DIR2/model.pt ...]

``train``: the backbone stage of ``bench/train_small_model.py`` (same 643 training groups, same ResNet-18
width 16, 128 px in / 32 px heatmaps, Adam 1e-3, no augmentation) with only the amount of training changed:
full passes over the groups (``--epochs``, ``--batch`` groups of 4 views a step) and the paper's schedule
(lr x 0.1 at 2/3 and 5/6 of the epochs), one thread. The shipped stage had 900 steps of 2 groups (2.8 passes).
Writes ``DIR/model.pt`` (never the shipped checkpoint) and ``DIR/train_summary.json``.

``eval``: the shipped backbone and the candidate on the same groups (held-out ``h36m_S11_walking_1``,
120 groups, and the 643 training groups): pooled single-view JDR all / occluded, epipolar Sum / Max on
each group's own crop cameras, per-joint single-view JDR, and the left/right swap diagnosis of
``bench/fusion_crossing.py``, and the held-out single-view JDR with the red and blue channels exchanged
(does the backbone tell left from right by the limb colours?). ``train --occluded-weight 0`` drops the
labels of occluder-hidden joints (the shipped recipe trains them at weight 1).
Writes ``bench/results/backbone_longer.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fusion_crossing as fc  # noqa: E402
import fusion_experiments as fe  # noqa: E402
import train_small_model as tsm  # noqa: E402
from _common import environment  # noqa: E402

from mvpose_ros.core.fusion.checkpoints import load_checkpoint  # noqa: E402
from mvpose_ros.training.dataset import MultiViewDataset  # noqa: E402
from mvpose_ros.training.fusion_fit import backbone_maps  # noqa: E402
from mvpose_ros.training.train import train  # noqa: E402

OUT = fe.ROOT / "bench" / "results" / "backbone_longer.json"


def run_train(args: argparse.Namespace) -> None:
    torch.set_num_threads(1)
    data = fe.train_groups(Path(args.work))
    if args.occluded_weight != 1.0:  # label weight of joints an occluder hides (1: trained like visible ones)
        data.weights = np.where(data.visibility, data.weights, args.occluded_weight * data.weights)
    steps_per_epoch = len(data) // args.batch
    lr_steps = [round(args.epochs * 2 / 3), round(args.epochs * 5 / 6)]
    cfg = tsm.stage_config(Path(args.out), {"kind": "none"}, args.epochs, steps_per_epoch, 1e-3, lr_steps,
                           args.batch, None)
    cfg["threads"] = 1
    result = train(cfg, dataset=data, resume=args.resume)
    summary = {"groups": len(data), "batch_groups": args.batch, "occluded_weight": args.occluded_weight,
               "epochs": args.epochs, "lr_steps": lr_steps,
               "steps": result.steps, "seconds": round(result.seconds, 1), "final_loss": result.final_loss,
               "shipped_stage": "900 steps x 2 groups (bench/results/fusion_train.json)", **environment()}
    (Path(args.out) / "train_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary), flush=True)


def run_band(args: argparse.Namespace) -> None:
    """Stage 2 of ``bench/train_small_model.py`` (the band fusion) on a candidate backbone, saved in fp16."""
    torch.set_num_threads(1)
    data = fe.train_groups(Path(args.work))
    band = {"kind": "epipolar_band", "sigma": 1.0, "max_sigma": 1.5, "cutoff": 2.0, "profile_bins": 4}
    work = Path(args.candidate).parent / "band"
    cfg = tsm.stage_config(work, band, 1, 60, 2e-2, [], 1, str(args.candidate))
    cfg["threads"] = 1
    result = train(cfg, dataset=data)
    tsm.save_fp16(work / "model.pt", Path(args.dst))
    print(f"band stage {result.steps} steps in {result.seconds:.0f} s -> {args.dst}", flush=True)


def left_right(per_joint: dict[str, float]) -> dict[str, list[float]]:
    """{pair: [left, right]} single-view JDR of the six left/right joint pairs."""
    return {n: [per_joint["l_" + n], per_joint["r_" + n]] for n in ("hip", "knee", "ankle", "shoulder", "elbow",
                                                                    "wrist")}


def colour_swapped(data: MultiViewDataset) -> MultiViewDataset:
    """The same groups with the red and blue channels exchanged: left limbs drawn red, right ones blue.

    A backbone that tells left from right by the renderer's limb colours swaps its left/right predictions
    on these; one that goes by the image layout (or body shape) scores about as on the rendered crops.
    """
    return MultiViewDataset(data.images[..., ::-1].copy(), data.crop_affines, data.heatmap_affines,
                            data.keypoints_2d, data.weights, data.visibility, data.rigs, data.spec)


def diagnose(backbone: torch.nn.Module, train_data, test, rpsm: bool = False) -> dict:
    """Every figure of one backbone on the held-out and the training groups (+ MPJPE after the RPSM)."""
    out = {}
    for name, data in (("held_out", test), ("training_groups", train_data)):
        maps = backbone_maps(backbone, data).clamp(min=0)
        table = {"Single": fe.scores(data, maps)}
        if name == "held_out":
            fused = {"Single": maps, "Sum": fe.per_group_fusion(data, maps, "sum"),
                     "Max": fe.per_group_fusion(data, maps, "max")}
            table.update({k: fe.scores(data, v) for k, v in fused.items() if k != "Single"})
            if rpsm:
                gt = fc.truth_3d(len(data))
                for k, v in fused.items():
                    table[k]["mpjpe_rpsm_mm"] = fc.mpjpe_rpsm(data, v, gt)
        joints = fc.per_joint(data, maps)
        out[name] = {"jdr": table, "single_per_joint": joints, "single_left_right": left_right(joints),
                     "swaps": fc.swap_diagnosis(data, maps)}
        if name == "held_out":
            swapped = colour_swapped(data)
            maps = backbone_maps(backbone, swapped).clamp(min=0)
            out[name]["red_blue_swapped_input"] = {"single": fe.scores(swapped, maps),
                                                   "single_left_right": left_right(fc.per_joint(swapped, maps))}
        print(name, json.dumps(out[name]["jdr"]), json.dumps(out[name]["single_left_right"]), flush=True)
    return out


def run_eval(args: argparse.Namespace) -> None:
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    work = Path(args.work)
    train_data, test = fe.train_groups(work), fe.held_out_groups(work)
    result = {"script": "bench/backbone_longer.py",
              "data": "643 training groups (6 clips, H36M rig S9, 4 occluders), held-out h36m_S11_walking_1 "
                      "120 groups; JDR @ 0.5 head size, pooled over (group, view, joint); Sum / Max on each "
                      "group's own crop cameras",
              "shipped": {"checkpoint": str(fe.CHECKPOINT.relative_to(fe.ROOT)), "training": "900 steps x 2 groups",
                          **diagnose(fe.load_checkpoint(fe.CHECKPOINT).backbone, train_data, test, args.rpsm)},
              "candidates": {}}
    for path in args.candidate:
        candidate = Path(path)
        summary = candidate.parent / "train_summary.json"
        print(candidate, flush=True)
        result["candidates"][candidate.parent.name] = {
            "checkpoint": str(candidate), "training": json.loads(summary.read_text()) if summary.is_file() else None,
            **diagnose(load_checkpoint(candidate).backbone, train_data, test, args.rpsm)}
    result.update({"eval_s": round(time.perf_counter() - t0, 1), **environment()})
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("train")
    p.add_argument("--out", default="/tmp/mvpose_backbone_longer")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--batch", type=int, default=8, help="groups (of 4 views) per step")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--occluded-weight", type=float, default=1.0, help="label weight of occluded joints")
    e = sub.add_parser("eval")
    e.add_argument("--candidate", nargs="+", required=True, help="backbone checkpoints (named by their folder)")
    e.add_argument("--out", default=str(OUT), help="result JSON")
    e.add_argument("--rpsm", action="store_true", help="also MPJPE after the RPSM (held-out Single / Sum / Max)")
    b = sub.add_parser("band", help="fit the band fusion on a candidate backbone (for bench/eval_fusion_jdr.py)")
    b.add_argument("--candidate", required=True, help="backbone checkpoint (DIR/model.pt)")
    b.add_argument("--dst", required=True, help="fp16 checkpoint to write (not the shipped one)")
    for q in (p, e, b):
        q.add_argument("--work", default="/tmp/mvpose_fusion_exp", help="fusion_experiments data cache")
    args = parser.parse_args()
    {"train": run_train, "eval": run_eval, "band": run_band}[args.command](args)


if __name__ == "__main__":
    main()
