"""Accuracy of triangulation, PSM (t = 0) and RPSM (t = 1, 3, 5, 10) on real motion through real cameras.

Like Table 2 of Qiu et al. 2019: MPJPE (mm) of the direct triangulation baseline (heatmap argmax with
Gaussian sub-pixel refinement per view, peak-confidence-weighted DLT through the full camera model) and
of the PSM / RPSM after t refinement passes, for the 2x2x2 and the 3x3x3 refinement grid, plus a
per-joint table, and the default with one option changed (``VARIANTS``). Scene (``rpsm_scene``): every
clip of ../shared/data/mocap (H36M S11 walking and sitting, S1 posing, CMU 131_01, three Bandai clips;
mm -> m), frames every view sees whole, through the real H36M S11 calibration (distortion included)
into 64x64 crop heatmaps (sigma 2 px). Conditions: ``clean`` (exact peaks), ``jitter`` (2D peaks
jittered by 5 px std in the image), ``corrupted`` (jitter plus an occluded joint in one view every
frame, a left/right limb swap in one view in 20 % of frames, a spurious 1.2x peak for one joint in one
view in 30 % of frames).

Limb priors: H36M training subjects (S1, S5, S7, S8; the shared file has no S6) from the bone-length
file, never the test subjects. The H36M clips carry S1's bone lengths (a training subject), so for them
the prior is close; the CMU and Bandai skeletons differ from H36M's by a few cm.

Run: ``.venv/bin/python bench/bench_rpsm_accuracy.py [--per-clip 60]``. Writes
``bench/results/rpsm_accuracy.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rpsm_scene as scene  # noqa: E402

from mvpose_ros.core.evaluation.metrics import mpjpe, mpjpe_per_joint  # noqa: E402
from mvpose_ros.core.geometry.triangulation import triangulate  # noqa: E402
from mvpose_ros.core.heatmaps.maps import apply_affine, argmax_subpixel, invert_affine  # noqa: E402
from mvpose_ros.core.heatmaps.views import HeatmapViews  # noqa: E402
from mvpose_ros.core.pose3d.limb_priors import LimbPriors  # noqa: E402
from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm  # noqa: E402
from mvpose_ros.core.skeleton import H36M17  # noqa: E402

PASSES_REPORTED = (0, 1, 3, 5, 10)
CONDITIONS = {"clean": (0.0, False), "jitter": (5.0, False), "corrupted": (5.0, True)}
VARIANTS = {
    "grid3_t10_visible_policy": RpsmConfig(outside_policy="visible"),
    "grid3_t10_catmull_rom": RpsmConfig(refine_interpolation="catmull_rom"),
    "grid3_t10_bilinear_passes": RpsmConfig(refine_interpolation="bilinear"),
}


def triangulate_heatmaps(maps: np.ndarray, to_heatmap: np.ndarray, rig) -> np.ndarray:
    uv, peak = argmax_subpixel(maps)  # (F, V, J, 2) heatmap px
    return triangulate(apply_affine(invert_affine(to_heatmap), uv), rig, peak)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-clip", type=int, default=60, help="frames per clip (default 60)")
    parser.add_argument("--out", default=str(scene.RESULTS / "rpsm_accuracy.json"))
    args = parser.parse_args()
    scene.require_shared()
    rig = scene.load_rig("S11")
    clips = scene.load_clips(rig, args.per_clip)
    poses = np.concatenate(list(clips.values()))
    views = scene.crops(rig, poses, seed=1)
    priors = LimbPriors.from_bone_length_file(scene.BONES_JSON)
    started = time.perf_counter()
    table: dict[str, dict[str, float]] = {}
    per_joint: dict[str, dict[str, list]] = {}
    per_clip: dict[str, dict[str, dict[str, float]]] = {}
    bounds = np.cumsum([0] + [len(c) for c in clips.values()])
    for condition, (jitter, corrupt) in CONDITIONS.items():
        maps = scene.render(views, jitter_px=jitter, corrupt=corrupt, seed=2)
        estimates = {"triangulation": triangulate_heatmaps(maps, views.to_heatmap, rig)}
        for grid in (2, 3):
            result = estimate_psm(maps, HeatmapViews.from_rig(rig, views.to_heatmap), priors,
                                  RpsmConfig(refine_grid=grid, passes=max(PASSES_REPORTED)))
            for t in PASSES_REPORTED:
                estimates[f"grid{grid}_t{t}"] = result.history[t]
        for name, variant in VARIANTS.items():  # the default (grid 3, 10 passes) with one option changed
            estimates[name] = estimate_psm(maps, HeatmapViews.from_rig(rig, views.to_heatmap), priors, variant).joints
        table[condition] = {name: round(1000 * mpjpe(est, poses), 2) for name, est in estimates.items()}
        per_joint[condition] = {
            name: [round(1000 * e, 1) for e in mpjpe_per_joint(estimates[name], poses)]
            for name in ("triangulation", "grid3_t0", "grid2_t10", "grid3_t10")
        }
        per_clip[condition] = {
            clip: {name: round(1000 * mpjpe(estimates[name][a:b], poses[a:b]), 2)
                   for name in ("triangulation", "grid3_t0", "grid2_t10", "grid3_t10")}
            for clip, a, b in zip(clips, bounds[:-1], bounds[1:])
        }
        print(condition, table[condition], flush=True)
    report = {
        **scene.machine(),
        "benchmark": "rpsm_accuracy",
        "frames": int(len(poses)),
        "clips": {name: len(c) for name, c in clips.items()},
        "cameras": "H36M S11 calibration (4 views, H36M distortion model)",
        "heatmaps": f"{scene.SIZE}x{scene.SIZE} crops around the person (side {scene.MARGIN} x bbox, "
                    f"+-5 % scale, 3 % shift), Gaussian sigma {scene.SIGMA} px",
        "limb_priors": priors.source,
        "config": {"bins": 16, "cube_size_m": 2.0, "epsilon_m": 0.15, "interpolation": "bilinear (t=0)",
                   "refine_interpolation": "bicubic (torch)", "outside_policy": "zero"},
        "conditions": {k: {"jitter_px": v[0], "corrupted": v[1]} for k, v in CONDITIONS.items()},
        "mpjpe_mm": table,
        "joint_names": list(H36M17.joint_names),
        "mpjpe_mm_per_joint": per_joint,
        "mpjpe_mm_per_clip": per_clip,
        "seconds": round(time.perf_counter() - started, 1),
    }
    Path(args.out).write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
