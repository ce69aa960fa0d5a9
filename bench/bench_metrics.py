"""Speed of the vectorized metrics and joint maps against per-frame / per-joint Python loops.

Baselines, run in the same process on the same data: ``procrustes_align`` vs a loop of one 3x3 SVD per
frame; ``COCO17_TO_H36M17`` vs a loop over target joints taking weighted means of their sources; ``jdr``
vs a loop over frames. Also records PA-MPJPE and MPJPE of the loop and vectorized versions (they agree).
Data: all frames of the shared H36M clips (real motion) with seeded 2 cm noise; synthetic COCO arrays.

Run: ``.venv/bin/python bench/bench_metrics.py`` (a few seconds). Writes ``bench/results/metrics.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from _common import best_time, environment

from mvpose_ros.core.evaluation.metrics import head_size_from_joints, jdr, mpjpe, pa_mpjpe, procrustes_align
from mvpose_ros.core.joint_maps import COCO17_TO_H36M17

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
OUT = ROOT / "bench" / "results" / "metrics.json"
SEED = 7
REPEATS = 3




def procrustes_loop(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    out = np.empty_like(pred)
    for f in range(pred.shape[0]):
        mp, mg = pred[f].mean(0), gt[f].mean(0)
        p, g = pred[f] - mp, gt[f] - mg
        u, s, vt = np.linalg.svd(p.T @ g)
        d = np.sign(np.linalg.det(vt.T @ u.T))
        rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        scale = (s * [1.0, 1.0, d]).sum() / (p**2).sum()
        out[f] = scale * p @ rot.T + mg
    return out


def joint_map_loop(points: np.ndarray) -> np.ndarray:
    out = np.full(points.shape[:-2] + (COCO17_TO_H36M17.target.num_joints, points.shape[-1]), np.nan)
    for t, entry in enumerate(COCO17_TO_H36M17.sources):
        if entry:
            out[..., t, :] = sum(w * points[..., i, :] for i, w in entry)
    return out


def jdr_loop(pred: np.ndarray, gt: np.ndarray, head: np.ndarray) -> np.ndarray:
    hits = np.zeros(gt.shape[1])
    for f in range(gt.shape[0]):
        hits += np.linalg.norm(pred[f] - gt[f], axis=-1) <= 0.5 * head[f]
    return hits / gt.shape[0]


def main() -> None:
    clips = sorted((SHARED / "data" / "mocap").glob("h36m_*.npz"))
    if not clips:
        sys.exit(f"no H36M clips under {SHARED / 'data' / 'mocap'}: this benchmark needs ../shared")
    gt = np.concatenate([np.load(c)["joints_3d_mm"] / 1000.0 for c in clips]).astype(np.float64)
    rng = np.random.default_rng(SEED)
    pred = gt + rng.normal(scale=0.02, size=gt.shape)
    coco = rng.uniform(0, 1000, size=(gt.shape[0], 4, 17, 2))
    gt_2d = gt[..., [0, 2]] * 400.0
    pred_2d = gt_2d + rng.normal(scale=5.0, size=gt_2d.shape)
    head = head_size_from_joints(gt_2d)

    results = {}
    for name, fast, slow in (
        ("procrustes_align", lambda: procrustes_align(pred, gt), lambda: procrustes_loop(pred, gt)),
        ("coco17_to_h36m17", lambda: COCO17_TO_H36M17(coco), lambda: joint_map_loop(coco)),
        ("jdr", lambda: jdr(pred_2d, gt_2d, head), lambda: jdr_loop(pred_2d, gt_2d, head)),
    ):
        t_fast, t_slow = best_time(fast, REPEATS), best_time(slow, REPEATS)
        results[name] = {"vectorized_s": t_fast, "loop_s": t_slow, "speedup": t_slow / t_fast}
    agreement = {
        "pa_mpjpe_m": pa_mpjpe(pred, gt),
        "pa_mpjpe_loop_m": mpjpe(procrustes_loop(pred, gt), gt),
        "mpjpe_m": mpjpe(pred, gt),
        "joint_map_max_diff": float(np.nanmax(np.abs(COCO17_TO_H36M17(coco) - joint_map_loop(coco)))),
        "jdr_max_diff": float(np.abs(jdr(pred_2d, gt_2d, head) - jdr_loop(pred_2d, gt_2d, head)).max()),
    }
    report = {
        **environment(),
        "frames": int(gt.shape[0]),
        "clips": [c.name for c in clips],
        "coco_shape": list(coco.shape),
        "timings": results,
        "agreement": agreement,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
