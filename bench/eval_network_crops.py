"""`mvpose eval --source network` per person crop and per fusion: JDR on all and on occluded joints, MPJPE.

    nice -n 10 .venv/bin/python bench/eval_network_crops.py [--frames 40] [--scale 0.5]

The bag: the shipped S11 walking clip (never trained on by the shipped model), every 2nd frame (25 sets/s),
through the real H36M S9 cameras at ``--scale`` of 1000 px, with 4 occluding pillars (seed 3), raw images.
Crops: the paper's ground-truth boxes, BlazePose's person detector, the tracked pose (the detector every
10 sets), the whole image resized (no crop). Fusion on the network's heatmaps: none, epipolar Sum, Max,
the checkpoint's learned band. Each row: ``jdr_percent`` and ``jdr_percent_occluded`` (Average over joint
groups), the joint-views each counts, MPJPE per method, seconds of the 2D stage per set. Writes
``bench/results/network_crops.json``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch
from _common import write_result
from eval_image_sources import _Quiet, _tree

from mvpose_ros.cli import main as cli
from mvpose_ros.core.evaluation.methods import EvalOptions
from mvpose_ros.io.bag_evaluation import evaluate_dataset
from mvpose_ros.stages.evaluation_stage import build_evaluation_stage

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "network_crops.json"
CROPS = ("ground_truth", "detector", "tracked", "whole")
FUSIONS = ("none", "sum", "max", "learned")


def run(bag: Path, crop: str, fusion: str) -> dict:
    stage, info = build_evaluation_stage("network", (64, 64), 2.0, crop=crop, fusion=fusion)
    start = time.perf_counter()
    s = evaluate_dataset(bag, "h36m", EvalOptions(source="network"), None, _Quiet(), stage=stage, stage_info=info)
    row = {"crop": crop, "fusion": fusion, "frames": s["frames"],
           "jdr_all_average": s["jdr_percent"]["Average"], "jdr_occluded_average": s["jdr_percent_occluded"]["Average"],
           "jdr_joint_views": s["jdr_joint_views"], "jdr_percent": s["jdr_percent"],
           "jdr_percent_occluded": s["jdr_percent_occluded"],
           "mpjpe_mm": {m: v["mpjpe_mm"] for m, v in s["methods"].items()},
           "seconds_2d_per_set": round(s["heatmap_seconds"] / s["frames"], 3),
           "seconds_total": round(time.perf_counter() - start, 1)}
    boxes = getattr(stage, "boxes", None)
    if hasattr(boxes, "tracked"):
        row["sets_tracked_detected"] = [boxes.tracked, boxes.detected]
    layer = stage.network.fusion_layer(4) if hasattr(stage, "network") else None
    if layer is not None and hasattr(layer, "operator_cache"):
        row["pair_cache_hits_misses"] = [layer.operator_cache.hits, layer.operator_cache.misses]
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--scale", type=float, default=0.5)
    parser.add_argument("--crops", nargs="+", default=list(CROPS), choices=CROPS)
    parser.add_argument("--fusions", nargs="+", default=list(FUSIONS), choices=FUSIONS)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows, tree = [], _tree()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        assert cli(["convert", "synthetic", "--frames", str(args.frames), "--stride", "2", "--scale", str(args.scale),
                    "--occluders", "4", "--seed", "3", "--raw-images", "--out", str(bag), "--quiet"]) == 0
        for crop in args.crops:
            for fusion in args.fusions:
                row = run(bag, crop, fusion)
                rows.append(row)
                print(f"{crop:13s} {fusion:8s} JDR {row['jdr_all_average']} occluded {row['jdr_occluded_average']} "
                      f"MPJPE {row['mpjpe_mm']} 2D {row['seconds_2d_per_set']} s/set", flush=True)
    write_result(OUT, {"bench": "network_crops", **tree, "frames": args.frames, "image_scale": args.scale,
                       "torch_threads": 1, "checkpoint": "mvpose_ros/data/models/fusion_small_h36m.pt",
                       "scene": "shipped S11 walking clip every 2nd frame, H36M S9 cameras, 4 pillars (seed 3), raw "
                                "images", "rows": rows})
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
