"""Real 4-camera clip (Pose2Sim demo): BlazePose -> triangulation / PSM / RPSM (+ epipolar fusion), label-free.

There is no 3D ground truth: each method is judged by ``core.quality`` (reprojection error against the
detections, bone-length std over time, leave-one-view-out error, pose rate), on the 12 limb joints.
Detections are cached in an .npz (default /tmp/mvpose_real_clip_detections.npz) so reruns skip BlazePose.

Usage: .venv/bin/python bench/bench_real_clip.py [--frames N] [--cache PATH] [--no-rpsm]
Writes bench/results/real_clip.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.detectors.blazepose import detect_images, iter_video_frames, keypoints_to_heatmaps  # noqa: E402
from mvpose_ros.core.evaluation.quality import LIMB_JOINTS, assess, json_ready  # noqa: E402
from mvpose_ros.core.geometry.triangulation import triangulate, triangulate_robust  # noqa: E402
from mvpose_ros.core.heatmaps.grid import heatmap_camera  # noqa: E402
from mvpose_ros.core.people.association import associate  # noqa: E402
from mvpose_ros.core.pose3d.limb_priors import LimbPriors  # noqa: E402

VIDEO_DIR = ROOT.parent / "shared" / "data" / "video" / "pose2sim_single"
RESULT = ROOT / "bench" / "results" / "real_clip.json"
#: Heatmap grid (width, height) for the 1080x1920 portrait views: 1/10 of the image (10 image px per cell).
GRID = (108, 192)
SIGMA = 2.0
#: Epipolar fusion's dense operator is (h w)^2 per view pair: 1/20 of the image keeps it ~0.25 s per frame
#: on one CPU thread (at 1/10 it costs seconds per frame), so fusion and its RPSM control run here.
FUSION_GRID = (54, 96)
FUSION_SIGMA = 1.0
MIN_CONFIDENCE = 0.5
#: Per-view median reprojection a view must stay under to join the person (association).
ASSOC_PX = 30.0


def load_detections(cache: Path, frames: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(F, V, 17, 2) px, (F, V, 17) and seconds per image of BlazePose (from the cache when present)."""
    if cache.exists():
        with np.load(cache) as data:
            if int(data["points"].shape[0]) >= frames:
                return data["points"][:frames], data["confidence"][:frames], float(data["seconds_per_image"])
    paths = [VIDEO_DIR / f"cam0{i}.mp4" for i in range(1, 5)]
    decoded = list(iter_video_frames(paths))[:frames]
    start = time.perf_counter()
    points, conf = detect_images(decoded, static_image_mode=True)
    per_image = (time.perf_counter() - start) / max(1, points.shape[0] * points.shape[1])
    np.savez_compressed(cache, points=points, confidence=conf, seconds_per_image=per_image)
    return points, conf, per_image


def heatmaps_and_cameras(rig, points, conf, grid=GRID, sigma=SIGMA):
    """(F, V, J, h, w) heatmaps rendered from the detections and the heatmap-grid cameras."""
    cams = [heatmap_camera(c, *grid) for c in rig]
    maps = np.stack([keypoints_to_heatmaps(points[:, v], np.where(conf[:, v] >= MIN_CONFIDENCE, conf[:, v], 0.0),
                                           (c.width, c.height), grid, sigma) for v, c in enumerate(rig)], axis=1)
    return maps, cams


def _associated_views(points, weights, rig) -> np.ndarray:
    """(V,) bool: the views ``core.association`` keeps for the one detected person of a frame."""
    persons = associate([p[None] for p in points], [w[None] for w in weights], rig, threshold_px=ASSOC_PX)
    keep = np.zeros(len(rig), dtype=bool)
    if persons:
        keep[[v for v, i in enumerate(persons[0].views) if i >= 0]] = True
    return keep


def summarize(name, poses, points, conf, rig, seconds):
    report = assess(poses, points, conf, rig, joints=LIMB_JOINTS, min_confidence=MIN_CONFIDENCE)
    report["seconds_per_frame"] = seconds
    print(f"{name:>24}: reproj {report['reprojection_px_median']:.1f} px "
          f"(f30-70 {report['reprojection_px_median_30_70']:.1f})"
          f"  bone std {report['bone_length_std_mm_median']:.1f} mm (MAD {report['bone_length_mad_mm_median']:.1f})"
          f"  loo {report['loo_px_median']:.1f} px"
          f"  pose rate {report['pose_rate']:.2f}  {seconds * 1e3:.1f} ms/frame", flush=True)
    return report


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/mvpose_real_clip_detections.npz"))
    parser.add_argument("--no-rpsm", action="store_true", help="skip PSM / RPSM (slow on a shared CPU)")
    args = parser.parse_args()
    if not VIDEO_DIR.exists():
        print(f"skipped: {VIDEO_DIR} is missing")
        return 0
    torch.set_num_threads(1)
    rig = load_shipped_rig("pose2sim_single")
    points, conf, det_seconds = load_detections(args.cache, args.frames)
    F = points.shape[0]
    usable = np.where((conf >= MIN_CONFIDENCE)[..., None], points, np.nan)
    weights = np.where(conf >= MIN_CONFIDENCE, conf, 0.0)
    results: dict[str, dict] = {}

    start = time.perf_counter()
    plain = triangulate(points, rig)  # every detection, weight 1: the shared README's "plain DLT"
    results["dlt_unweighted"] = summarize("dlt_unweighted", plain, points, conf, rig,
                                          (time.perf_counter() - start) / F)
    start = time.perf_counter()
    dlt = triangulate(usable, rig, weights)
    results["dlt"] = summarize("dlt", dlt, points, conf, rig, (time.perf_counter() - start) / F)
    start = time.perf_counter()
    robust, _ = triangulate_robust(usable, rig, weights)
    results["robust"] = summarize("robust", robust, points, conf, rig, (time.perf_counter() - start) / F)

    start = time.perf_counter()
    chosen = np.stack([_associated_views(usable[f], weights[f], rig) for f in range(F)])  # (F, V) bool
    assoc = triangulate(np.where(chosen[:, :, None, None], usable, np.nan), rig, weights * chosen[:, :, None])
    results["association+dlt"] = summarize("association+dlt", assoc, points, conf, rig,
                                           (time.perf_counter() - start) / F)
    results["association+dlt"]["views_used_mean"] = float(chosen.sum(axis=1).mean())
    results["association+dlt"]["frames_rejected_per_view"] = {
        rig[v].name: [int(f) for f in np.flatnonzero(~chosen[:, v])] for v in range(len(rig))}

    if not args.no_rpsm:
        from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm
        from mvpose_ros.stages.heatmap_sources import EpipolarFuser

        priors = LimbPriors.default()
        maps, cams = heatmaps_and_cameras(rig, points, conf)
        for name, config in (("psm", RpsmConfig(passes=0)), ("rpsm", RpsmConfig())):
            start = time.perf_counter()
            poses = estimate_psm(maps, cams, priors, config).joints
            results[name] = summarize(name, poses, points, conf, rig, (time.perf_counter() - start) / F)
        start = time.perf_counter()
        kept = np.where(chosen[:, :, None, None, None], maps, np.nan)  # a rejected view: NaN maps (missing)
        poses = estimate_psm(kept, cams, priors, RpsmConfig()).joints
        results["association+rpsm"] = summarize("association+rpsm", poses, points, conf, rig,
                                                (time.perf_counter() - start) / F)
        maps, cams = heatmaps_and_cameras(rig, points, conf, FUSION_GRID, FUSION_SIGMA)
        start = time.perf_counter()
        poses = estimate_psm(maps, cams, priors, RpsmConfig()).joints
        results["rpsm_coarse"] = summarize("rpsm_coarse", poses, points, conf, rig, (time.perf_counter() - start) / F)
        fuser = EpipolarFuser("sum")
        start = time.perf_counter()
        fuser(maps[0], cams)  # builds and caches the operator
        build_seconds = time.perf_counter() - start
        start = time.perf_counter()
        fused = np.stack([fuser(m, cams) for m in maps])
        fusion_seconds = (time.perf_counter() - start) / F
        start = time.perf_counter()
        poses = estimate_psm(fused, cams, priors, RpsmConfig()).joints
        rpsm_seconds = (time.perf_counter() - start) / F
        name = "epipolar_sum+rpsm_coarse"
        results[name] = summarize(name, poses, points, conf, rig, fusion_seconds + rpsm_seconds)
        results[name].update(fusion_seconds_per_frame=fusion_seconds, rpsm_seconds_per_frame=rpsm_seconds,
                             fusion_operator_build_seconds=build_seconds)

    out = {
        "name": "real_clip",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": platform.node(), "cpu_count": __import__("os").cpu_count(),
        "python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
        "clip": "pose2sim_single (4 views, 1080x1920, 60 fps)", "frames": F, "joints": "12 limb joints",
        "detector": {"name": "mediapipe BlazePose full (static image mode)",
                     "seconds_per_image": det_seconds, "min_confidence": MIN_CONFIDENCE},
        "heatmaps": {"grid": list(GRID), "sigma_px": SIGMA, "amplitude": "BlazePose visibility",
                     "coarse_grid": list(FUSION_GRID), "coarse_sigma_px": FUSION_SIGMA,
                     "note": "*_coarse methods use the coarse grid (epipolar fusion's dense operator)"},
        "torch_threads": 1,
        "methods": results,
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(json_ready(out), indent=2) + "\n")
    print(f"wrote {RESULT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
