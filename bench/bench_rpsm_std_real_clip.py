"""Sanity check of the RPSM's per-joint std on the real 4-camera clip (Pose2Sim demo), label-free.

There is no 3D ground truth. Each view in turn is held out: the RPSM solves from the other three views'
BlazePose detections (rendered as heatmaps like ``bench_real_clip.py``), and its estimate is projected into
the held-out view. A std that means something predicts there: the held-out reprojection error (px, where
that view's detection has confidence >= 0.5) should grow with the std projected into that view (std x
focal / depth, px). Reported per std variant (``bench_rpsm_accuracy.STD_VARIANTS``): Spearman pooled and
per frame, and the held-out error per fifth of the std. The held-out detection has its own noise and
failures (frames ~30-70), so this ranks less than the simulated rows; it checks direction and scale only.
Second check, in 3D: the shift between the 3-view and the 4-view estimate (mm) against the 3-view std.
Also: the 4-view std per joint (median, mm) and in frames 30-70 against the rest.

Usage: .venv/bin/python bench/bench_rpsm_std_real_clip.py [--cache PATH] [--frames N]
Writes bench/results/rpsm_std_real_clip.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_real_clip as clip  # noqa: E402
import rpsm_scene as scene  # noqa: E402
from bench_rpsm_accuracy import STD_VARIANTS, _ranks, _spearman_per_frame, _StdVariants  # noqa: E402

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.pose3d.limb_priors import LimbPriors  # noqa: E402
from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm  # noqa: E402
from mvpose_ros.core.skeleton import H36M17  # noqa: E402

RESULT = Path(__file__).resolve().parent / "results" / "rpsm_std_real_clip.json"
HARD = slice(30, 71)  # the leaning pose with the arms up: single-view detection failures (shared README)


def _solve(maps: np.ndarray, cams, priors) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """RPSM joints (F, J, 3) m and each std variant (F, J) m, one tracker for the clip (one person)."""
    with _StdVariants(maps.shape[:3:2]) as variants:
        result = estimate_psm(maps, cams, priors, RpsmConfig())
    solved = np.isfinite(result.joints[..., 0])
    return result.joints, {k: np.where(solved, v, np.nan) for k, v in variants.std.items()}


def _held_out(rig, joints: np.ndarray, std: np.ndarray, points: np.ndarray, conf: np.ndarray, view: int):
    """Held-out reprojection error (F, J) px and the std projected into that view (F, J) px."""
    cam = rig[view]
    error = np.linalg.norm(cam.project(joints) - points[:, view], axis=-1)
    depth = (joints - cam.center) @ cam.R[2]  # along the optical axis
    spread = std * float(np.mean(np.diag(cam.K)[:2])) / depth
    seen = (conf[:, view] >= clip.MIN_CONFIDENCE) & np.isfinite(error) & (depth > 0)
    return np.where(seen, error, np.nan), np.where(seen, spread, np.nan)


def _summary(error: np.ndarray, spread: np.ndarray, unit: str, scale: float = 1.0) -> dict:
    """Spearman of (F, J) ``spread`` and ``error`` pooled and per frame, RMS error over sqrt(3) RMS spread
    (3D) or over sqrt(2) RMS spread (image), and medians per fifth of the spread, in ``unit`` (x ``scale``).
    """
    ok = np.isfinite(error) & np.isfinite(spread)
    e, s = error[ok], spread[ok]
    fifth = np.minimum((5 * _ranks(s) / len(s)).astype(int), 4)
    dims = 3 if unit == "mm" else 2
    return {"spearman_pooled": round(float(np.corrcoef(_ranks(e), _ranks(s))[0, 1]), 3),
            "spearman_per_frame": round(_spearman_per_frame(np.where(ok, error, np.nan),
                                                            np.where(ok, spread, np.nan)), 3),
            f"rms_error_over_sqrt{dims}_rms_std": round(float(np.sqrt(np.mean(e ** 2) / (dims * np.mean(s ** 2)))), 2),
            "entries": int(ok.sum()),
            "by_std_fifth": {f"median_error_{unit}": [round(scale * float(np.median(e[fifth == q])), 1)
                                                      for q in range(5)],
                             f"median_std_{unit}": [round(scale * float(np.median(s[fifth == q])), 1)
                                                    for q in range(5)]}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, default=Path("/tmp/mvpose_real_clip_detections.npz"),
                        help="BlazePose detections cache of bench_real_clip.py (made when missing)")
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args()
    if not clip.VIDEO_DIR.exists():
        raise SystemExit(f"missing {clip.VIDEO_DIR}: the shared 4-camera clip is needed")
    started = time.perf_counter()
    rig = load_shipped_rig("pose2sim_single")
    points, conf, _ = clip.load_detections(args.cache, args.frames)
    priors = LimbPriors.default()
    maps, cams = clip.heatmaps_and_cameras(rig, points, conf)
    V = len(rig)
    every, every_std = _solve(maps, cams, priors)
    found = {name: {"error": [], "spread": [], "shift": [], "std": []} for name in STD_VARIANTS}
    for view in range(V):
        kept = maps.copy()
        kept[:, view] = np.nan  # held out: a missing view
        joints, std = _solve(kept, cams, priors)
        for name, values in std.items():
            e, s = _held_out(rig, joints, values, points, conf, view)
            for key, value in zip(found[name], (e, s, np.linalg.norm(joints - every, axis=-1), values)):
                found[name][key].append(value)
    found = {name: {k: np.concatenate(v) for k, v in lists.items()} for name, lists in found.items()}
    held_out = {name: _summary(f["error"], f["spread"], "px") for name, f in found.items()}
    shift = {name: _summary(f["shift"], f["std"], "mm", 1000.0) for name, f in found.items()}
    joints, std = every, every_std
    hard = np.zeros(len(joints), bool)
    hard[HARD] = True
    all_views = {name: {"median_std_mm_per_joint": dict(zip(H36M17.joint_names,
                                                            np.round(1000 * np.nanmedian(v, axis=0), 1).tolist())),
                        "median_std_mm_frames_30_70": round(1000 * float(np.nanmedian(v[hard])), 1),
                        "median_std_mm_other_frames": round(1000 * float(np.nanmedian(v[~hard])), 1)}
                 for name, v in std.items()}
    report = {**scene.machine(), "benchmark": "rpsm_std_real_clip", "frames": int(len(points)),
              "clip": "shared/data/video/pose2sim_single, BlazePose detections (bench_real_clip.py's cache)",
              "heatmaps": f"{clip.GRID[0]}x{clip.GRID[1]} grid, sigma {clip.SIGMA} px, confidence >= "
                          f"{clip.MIN_CONFIDENCE}", "held_out_reprojection": held_out,
              "shift_3_to_4_views": shift, "all_views": all_views,
              "seconds": round(time.perf_counter() - started, 1)}
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    for name in STD_VARIANTS:
        for label, row in (("held-out px", held_out[name]), ("shift mm", shift[name])):
            print(name, label, {k: v for k, v in row.items() if k != "by_std_fifth"}, row["by_std_fifth"])
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
