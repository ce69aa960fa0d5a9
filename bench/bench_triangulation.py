"""Triangulation accuracy vs pixel noise on real H36M cameras and motion, and batched-DLT throughput.

Every frame of the shared H36M mocap clips is projected through subject S11's four real cameras
(full h36m distortion model), corrupted, and triangulated back; MPJPE is in mm over all joints,
averaged over every subset of the cameras of a size (6 pairs, 4 triples, 1 quadruple); the median
per subset is averaged the same way. Points a method returns as NaN are left out (see valid_fraction).

Noise: each detection gets Gaussian noise of std ``sigma * s`` px per axis, with a per-detection
reliability ``s`` log-uniform in [0.5, 2] (geometric mean 1); its confidence is ``1 / s``. ``dlt``
ignores confidences, ``weighted`` uses them, ``refined`` is weighted plus 3 Gauss-Newton steps
(no-outlier runs only), ``robust`` is ``triangulate_robust`` (weighted), threshold max(20, 6 sigma) px.
Outliers: a fraction of detections is moved by 50-300 px in a random direction, keeping its
confidence (a confident wrong detection, as from a left/right swap).

Run: ``.venv/bin/python bench/bench_triangulation.py`` (5 to 10 minutes on 2 busy cores).
Writes ``bench/results/triangulation_noise.json``.
"""

from __future__ import annotations

import json
import sys
from itertools import combinations
from pathlib import Path

import numpy as np
from _common import best_time, environment

from mvpose_ros.core.calibration.h36m import load_h36m
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.geometry.triangulation import (
    DEFAULT_THRESHOLD_PX,
    refine_points,
    triangulate,
    triangulate_dlt,
    triangulate_robust,
)

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
OUT = ROOT / "bench" / "results" / "triangulation_noise.json"
SIGMAS = (0.0, 0.5, 1.0, 2.0, 5.0, 10.0)
OUTLIER_RATES = (0.0, 0.1)
METHODS = ("dlt", "weighted", "refined", "robust")
SEED = 20240611


def load_poses() -> tuple[np.ndarray, list[str]]:
    """(F, 17, 3) metres: all frames of the shared H36M clips."""
    clips = sorted((SHARED / "data" / "mocap").glob("h36m_*.npz"))
    if not clips:
        sys.exit(f"no H36M clips under {SHARED / 'data' / 'mocap'}: this benchmark needs ../shared")
    return np.concatenate([np.load(c)["joints_3d_mm"] / 1000.0 for c in clips]), [c.name for c in clips]


def corrupt(uv: np.ndarray, sigma: float, outlier_rate: float, rng: np.random.Generator):
    """(..., V, N, 2) clean pixels -> (noisy pixels, confidences (..., V, N))."""
    reliability = np.exp(rng.uniform(np.log(0.5), np.log(2.0), size=uv.shape[:-1]))
    noisy = uv + rng.normal(size=uv.shape) * (sigma * reliability)[..., None]
    if outlier_rate:
        hit = rng.random(uv.shape[:-1]) < outlier_rate
        angle = rng.uniform(0, 2 * np.pi, size=uv.shape[:-1])
        length = rng.uniform(50.0, 300.0, size=uv.shape[:-1])
        offset = np.stack([np.cos(angle), np.sin(angle)], axis=-1) * length[..., None]
        noisy = np.where(hit[..., None], noisy + offset, noisy)
    return noisy, 1.0 / reliability


def robust_threshold(sigma: float) -> float:
    """Inlier threshold for a noise level: ~3 std of the noisiest detections (s = 2), at least the default."""
    return max(DEFAULT_THRESHOLD_PX, 6.0 * sigma)


def run_method(method: str, uv: np.ndarray, conf: np.ndarray, rig: CameraRig, sigma: float) -> np.ndarray:
    if method == "dlt":
        return triangulate(uv, rig)
    if method == "weighted":
        return triangulate(uv, rig, conf)
    if method == "refined":
        return refine_points(triangulate(uv, rig, conf), uv, rig, conf, iterations=3)
    return triangulate_robust(uv, rig, conf, threshold_px=robust_threshold(sigma))[0]


def accuracy(poses: np.ndarray, rig: CameraRig) -> list[dict]:
    rng = np.random.default_rng(SEED)
    clean = np.moveaxis(rig.project(poses), 0, -3)  # (F, V, J, 2)
    rows = []
    for rate in OUTLIER_RATES:
        for sigma in SIGMAS:
            noisy, conf = corrupt(clean, sigma, rate, rng)
            for views in (2, 3, 4):
                subsets = list(combinations(range(len(rig)), views))
                for method in METHODS:
                    if method == "refined" and rate:
                        continue  # Gauss-Newton cannot undo outliers; it only costs time there
                    per_subset, medians, valid = {}, [], []
                    for subset in subsets:
                        sub = rig.subset(list(subset))
                        est = run_method(method, noisy[:, list(subset)], conf[:, list(subset)], sub, sigma)
                        err = np.linalg.norm(est - poses, axis=-1) * 1000.0
                        per_subset["+".join(sub.names)] = float(np.nanmean(err))
                        medians.append(float(np.nanmedian(err)))
                        valid.append(float(np.mean(np.isfinite(err))))
                    rows.append({
                        "views": views, "sigma_px": sigma, "outlier_rate": rate, "method": method,
                        "mpjpe_mm": float(np.mean(list(per_subset.values()))),
                        "median_mm": float(np.mean(medians)),
                        "valid_fraction": float(np.mean(valid)),
                        "threshold_px": robust_threshold(sigma) if method == "robust" else None,
                        "mpjpe_mm_per_subset": per_subset,
                    })
                    row = rows[-1]
                    print(f"outliers {rate:.0%} sigma {sigma:4.1f} views {views} {method:8s} "
                          f"{row['mpjpe_mm']:9.2f} mm (median {row['median_mm']:7.2f}) "
                          f"valid {row['valid_fraction']:.3f}", flush=True)
    return rows


def ignoring_distortion(poses: np.ndarray, rig: CameraRig) -> dict:
    """Noise-free 4-view MPJPE with and without undistorting first: what the lens model is worth."""
    clean = np.moveaxis(rig.project(poses), 0, -3)
    raw = triangulate_dlt(clean, rig.projection_matrices)
    full = triangulate(clean, rig)
    return {"views": 4, "sigma_px": 0.0,
            "mpjpe_mm_undistorted": float(np.mean(np.linalg.norm(full - poses, axis=-1)) * 1000.0),
            "mpjpe_mm_distorted_pixels_as_pinhole": float(np.mean(np.linalg.norm(raw - poses, axis=-1)) * 1000.0)}


def dlt_naive(points_2d: np.ndarray, projections: np.ndarray) -> np.ndarray:
    """Baseline: the same algebra, one point and one view at a time (V, N, 2) -> (N, 3)."""
    out = np.empty((points_2d.shape[1], 3))
    for n in range(points_2d.shape[1]):
        rows = []
        for v in range(points_2d.shape[0]):
            u, w = points_2d[v, n]
            P = projections[v]
            rows += [u * P[2] - P[0], w * P[2] - P[1]]
        h = np.linalg.svd(np.array(rows))[2][-1]
        out[n] = h[:3] / h[3]
    return out




def throughput(poses: np.ndarray, rig: CameraRig) -> dict:
    P = rig.projection_matrices
    uv = np.moveaxis(rig.project(poses), 0, -3)
    ideal = np.stack([cam.undistort_points(uv[:, v]) for v, cam in enumerate(rig)], axis=1)  # (F, V, J, 2)
    n_batched = ideal.shape[0] * ideal.shape[2]
    t_batched = best_time(lambda: triangulate_dlt(ideal, P))
    t_full = best_time(lambda: triangulate(uv, rig))
    t_robust = best_time(lambda: triangulate_robust(uv, rig), repeats=1)
    naive_in = np.moveaxis(ideal, 1, 0).reshape(len(rig), -1, 2)[:, :4000]
    t_naive = best_time(lambda: dlt_naive(naive_in, P), repeats=2)
    naive_out = dlt_naive(naive_in, P)
    batched_out = triangulate_dlt(naive_in, P)
    rates = {
        "batched_dlt_points_per_s": n_batched / t_batched,
        "naive_loop_dlt_points_per_s": naive_in.shape[1] / t_naive,
        "triangulate_with_undistortion_points_per_s": n_batched / t_full,
        "triangulate_robust_points_per_s": n_batched / t_robust,
    }
    rates["speedup_batched_vs_naive"] = rates["batched_dlt_points_per_s"] / rates["naive_loop_dlt_points_per_s"]
    rates["views"] = len(rig)
    rates["points_batched"] = n_batched
    rates["points_naive"] = int(naive_in.shape[1])
    rates["max_gap_batched_vs_naive_mm"] = float(np.max(np.abs(batched_out - naive_out)) * 1000.0)
    rates["note"] = ("batched: one call on all frames and joints (two SVD passes: DLT + depth reweighting); "
                     "naive: one unweighted SVD per point built with Python loops, no reweighting")
    return rates


def main() -> int:
    calib = SHARED / "data" / "cameras" / "h36m_cameras.json"
    if not calib.is_file():
        sys.exit(f"{calib} not found: this benchmark needs ../shared")
    rig = load_h36m(calib, subject="S11")
    poses, clips = load_poses()
    result = {
        "name": "triangulation_noise",
        **environment(),
        "data": {"clips": clips, "frames": int(poses.shape[0]), "joints": int(poses.shape[1]), "subject": "S11",
                 "cameras": rig.names, "image_sizes": [[c.width, c.height] for c in rig]},
        "noise_model": ("per detection N(0, (sigma*s)^2) px per axis, s log-uniform in [0.5, 2], confidence 1/s; "
                        "outliers: 50-300 px displacement in a random direction, confidence kept"),
        "methods": {"dlt": "triangulate, no confidences", "weighted": "triangulate with confidences",
                    "refined": "weighted + refine_points(iterations=3)",
                    "robust": "triangulate_robust with confidences, threshold max(20, 6 sigma) px"},
        "seed": SEED,
        "throughput": throughput(poses, rig),
        "distortion_ablation": ignoring_distortion(poses, rig),
        "accuracy": accuracy(poses, rig),
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
