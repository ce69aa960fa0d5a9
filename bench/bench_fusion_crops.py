"""Fusion on moving person crops: rebuilding the epipolar operators per set, before and after the cache.

    nice -n 10 .venv/bin/python bench/bench_fusion_crops.py [--sets 40] [--repeats 3]

A person crop gives each view a new heatmap-grid camera every set, and the network's fusion layer then
needs new operators (``set_cameras``) before it runs. Here: the shipped S11 walking clip (every 2nd
frame, 25 sets/s of a 50 Hz clip) through the real H36M S9 cameras (1000 px), one square crop per view
around the person (training's box rule on the projected pose, which is what ``crop: tracked`` does with
the previous set's estimate), the shipped model's 128 px input and 32x32 heatmaps, 17 joints. Per set:
``set_cameras(crop grids)`` and the fused forward, for the shipped checkpoint's learned band fusion and
the epipolar Sum. Compared in the same process, alternating, with the code of commit ``BASELINE``
(before the faster band construction and the pair cache; ``legacy_rpsm.load`` extracts it): exact
boxes (every crop moves: no cache hits, the construction alone) and boxes snapped to 1 heatmap px
(``stages.person_crops.snap_boxes``, fusion_node's default ``box_step``). Times are the fastest of the
repeats. Writes ``bench/results/fusion_crops.json``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import legacy_rpsm
import numpy as np
import torch
from _common import write_result

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.fusion.checkpoints import load_checkpoint
from mvpose_ros.core.fusion.geometric import EpipolarFusion
from mvpose_ros.core.fusion.inputs import CropSpec, person_boxes
from mvpose_ros.core.heatmaps.maps import apply_affine, render_gaussians
from mvpose_ros.io.synthetic import load_motion
from mvpose_ros.stages.evaluation_stage import SHIPPED_CHECKPOINT
from mvpose_ros.stages.person_crops import snap_boxes

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "fusion_crops.json"
BASELINE = "8c86ca6"
SPEC = CropSpec(input_size=128, heatmap_size=32)


def crop_sets(sets: int, box_step: float) -> tuple[list, list]:
    """Per set: the 4 crop heatmap-grid cameras and (1, 4, 17, 32, 32) Gaussians at the projected joints."""
    rig = load_shipped_rig("h36m_S9")
    motion = load_motion()
    grids, maps = [], []
    for frame in range(0, 2 * sets, 2):
        joints = motion.joints[frame % motion.num_frames]
        uv = np.stack([c.project(joints) for c in rig])
        centres, sides = snap_boxes(*person_boxes(uv, SPEC.margin, SPEC.min_box_px), SPEC.heatmap_size, box_step)
        _, to_heatmap = SPEC.affines(centres, sides)
        grids.append([c.with_affine(A, SPEC.heatmap_size, SPEC.heatmap_size) for c, A in zip(rig, to_heatmap)])
        hm = render_gaussians(apply_affine(to_heatmap, uv), SPEC.heatmap_size, SPEC.heatmap_size, sigma=1.0)
        maps.append(torch.from_numpy(np.where(hm > 1e-6, hm, 0.0).astype(np.float32))[None])
    return grids, maps


def run_sequence(layer, grids: list, maps: list) -> tuple[float, list]:
    """Seconds for the whole sequence (set_cameras + forward per set) and the outputs."""
    outputs = []
    start = time.perf_counter()
    with torch.no_grad():
        for cams, x in zip(grids, maps):
            layer.set_cameras(cams)
            outputs.append(layer(x))
    return time.perf_counter() - start, outputs


def layers(legacy) -> dict:
    """Each fused layer by name: (factory of the new one, factory of the baseline commit's)."""
    def band_new():
        return load_checkpoint(SHIPPED_CHECKPOINT).fusion.eval()

    def band_old():
        return legacy.core.fusion.checkpoints.load_checkpoint(SHIPPED_CHECKPOINT).fusion.eval()

    def sum_new():
        return EpipolarFusion(4, (32, 32), reduce="sum")

    def sum_old():
        return legacy.core.fusion.geometric.EpipolarFusion(4, (32, 32), reduce="sum")

    return {"learned_band (shipped)": (band_new, band_old), "epipolar_sum": (sum_new, sum_old)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sets", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    legacy = legacy_rpsm.load(BASELINE)
    import mvpose_legacy.core.fusion.checkpoints  # noqa: F401  (submodules the factories reach)
    import mvpose_legacy.core.fusion.geometric  # noqa: F401

    load_before = os.getloadavg()[0]
    rows = {}
    for boxes, step in (("exact boxes", 0.0), ("boxes snapped to 1 heatmap px", 1.0)):
        grids, maps = crop_sets(args.sets, step)
        distinct = len({tuple(np.round(c.K, 9).tobytes() for c in cams) for cams in grids})
        for name, (new, old) in layers(legacy).items():
            best = {"baseline": np.inf, "new": np.inf}
            hits = misses = 0
            diff = 0.0
            for _ in range(args.repeats):  # alternate, each run on fresh layers (a cold cache)
                t_old, out_old = run_sequence(old(), grids, maps)
                layer = new()
                t_new, out_new = run_sequence(layer, grids, maps)
                best["baseline"], best["new"] = min(best["baseline"], t_old), min(best["new"], t_new)
                hits, misses = layer.operator_cache.hits, layer.operator_cache.misses
                diff = max(float((a - b).abs().max()) for a, b in zip(out_old, out_new))
            rows[f"{name}, {boxes}"] = {
                "sets": args.sets, "distinct_crop_sets": distinct,
                "ms_per_set_baseline": round(1000 * best["baseline"] / args.sets, 2),
                "ms_per_set_new": round(1000 * best["new"] / args.sets, 2),
                "speedup": round(best["baseline"] / best["new"], 2),
                "pair_cache_hits": hits, "pair_cache_misses": misses,
                "max_abs_output_diff_vs_baseline": diff}
            print(f"{name:24s} {boxes:32s} {rows[f'{name}, {boxes}']}", flush=True)
    write_result(OUT, {"bench": "fusion_crops", "baseline_commit": BASELINE, "load_average_1min_before": load_before,
                       "torch_threads": 1, "scene": "shipped S11 walking clip every 2nd frame, H36M S9 cameras, "
                       "crops 1.25 x the projected joints' extent, 128 px input, 32x32 heatmaps", "rows": rows})
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
