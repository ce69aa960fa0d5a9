"""Adapt the small fusion network to the real Pose2Sim rig with pseudo labels (Qiu et al. 2019, sec. 3.3).

Pseudo labels: cached BlazePose detections (the single-view model) on the 100 frames of the real clip,
triangulated robustly; a joint-view is labelled with the reprojection of its 3D point, weight 1 where that
view's detection agrees within ``--threshold`` px (full resolution) and the point rests on >= 2 agreeing
views, weight 0 otherwise (the rule of ``core.fusion.harvest``). Person crops (128 px input, 32 px heatmaps)
come from each view's BlazePose keypoint box. Fine-tuning starts from the committed checkpoint (backbone and
its epipolar-band fusion, re-pointed at each group's crop cameras), CPU, a fixed wall-clock budget.

Evaluation: the network's heatmaps (before and after fusion) are resampled from each crop onto the same
whole-image grid that ``bench_real_clip.py`` uses (108x192), then RPSM, then ``core.quality`` on the 12 limb
joints, next to BlazePose + RPSM recomputed in this process. There is no held-out real data: variant
``all`` trains on all 100 frames (train = test), variant ``holdout`` leaves frames 30-70 out of training and
reports them separately. The label-free figures measure agreement with BlazePose, which also made the labels.

Usage: nice -n 10 .venv/bin/python bench/adapt_real_clip.py [--minutes M] [--variants holdout,all]
Writes bench/results/real_clip_adapted.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from _common import write_result  # noqa: E402
from bench_real_clip import GRID, MIN_CONFIDENCE, SIGMA, VIDEO_DIR, heatmaps_and_cameras, load_detections  # noqa: E402

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.detectors.blazepose import iter_video_frames  # noqa: E402
from mvpose_ros.core.evaluation.quality import LIMB_JOINTS, assess, json_ready  # noqa: E402
from mvpose_ros.core.fusion.checkpoints import load_checkpoint  # noqa: E402
from mvpose_ros.core.fusion.inputs import CropSpec, normalize_images, person_boxes  # noqa: E402
from mvpose_ros.core.fusion.model import multiview_loss  # noqa: E402
from mvpose_ros.core.geometry.triangulation import triangulate_robust  # noqa: E402
from mvpose_ros.core.heatmaps.grid import heatmap_camera  # noqa: E402
from mvpose_ros.core.heatmaps.maps import apply_affine, compose_affine, heatmap_affine, invert_affine  # noqa: E402
from mvpose_ros.core.pose3d.limb_priors import LimbPriors  # noqa: E402
from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm  # noqa: E402
from mvpose_ros.training.dataset import MultiViewDataset  # noqa: E402
from mvpose_ros.training.train import forward_groups  # noqa: E402

CHECKPOINT = ROOT / "mvpose_ros" / "data" / "models" / "fusion_small_h36m.pt"
RESULT = ROOT / "bench" / "results" / "real_clip_adapted.json"
HOLDOUT = (30, 70)


def pseudo_labels(points, conf, rig, threshold_px):
    """(labels (F, V, J, 2) px, weights (F, V, J) 0/1): reprojected robust triangulation, agreeing views only."""
    usable = np.where((conf >= MIN_CONFIDENCE)[..., None], points, np.nan)
    weights = np.where(conf >= MIN_CONFIDENCE, conf, 0.0)
    joints, inliers = triangulate_robust(usable, rig, weights, threshold_px=threshold_px, min_views=2)
    reproj = np.moveaxis(rig.project(joints), 0, 1)
    supported = inliers.sum(axis=-2) >= 2
    with np.errstate(invalid="ignore"):
        keep = inliers & supported[:, None, :] & (np.linalg.norm(reproj - usable, axis=-1) < threshold_px)
    return reproj, keep.astype(np.float32)


def crops(points, conf, spec):
    """Person crops (F, V, S, S, 3) uint8 and (crop, heatmap) affines (F, V, 2, 3) from BlazePose boxes."""
    usable = np.where((conf >= MIN_CONFIDENCE)[..., None], points, np.nan)
    fallback = ~np.isfinite(usable).all(-1).any(-1)  # a view with no confident joint: use every joint
    usable[fallback] = points[fallback]
    centers, sides = person_boxes(usable, spec.margin, spec.min_box_px)
    crop_a, heat_a = spec.affines(centers, sides)
    S = spec.input_size
    paths = [VIDEO_DIR / f"cam0{i}.mp4" for i in range(1, 5)]
    out = np.zeros((*points.shape[:2], S, S, 3), dtype=np.uint8)
    for f, images in enumerate(iter_video_frames(paths)):
        if f >= len(out):
            break
        for v, img in enumerate(images):
            out[f, v] = cv2.warpAffine(img, crop_a[f, v], (S, S), flags=cv2.INTER_LINEAR)
    return out, crop_a, heat_a


def network_heatmaps(model, dataset, batch=4):
    """(before, after) (F, V, J, h, w) numpy from the model on every group (fusion on each group's crops)."""
    model.eval()
    before, after = [], []
    with torch.no_grad():
        for start in range(0, len(dataset), batch):
            idx = torch.arange(start, min(start + batch, len(dataset)))
            images = normalize_images(dataset.images[idx.numpy()])
            b, a = forward_groups(model, images, idx, dataset)
            before.append(b.numpy())
            after.append(a.numpy())
    return np.concatenate(before), np.concatenate(after)


def to_grid(maps, heat_affines, rig, grid=GRID):
    """Crop heatmaps (F, V, J, h, h) -> whole-image grid heatmaps (F, V, J, gh, gw), zero outside the crop."""
    F, V, J, h, _ = maps.shape
    gw, gh = grid
    xs, ys = np.meshgrid(np.arange(gw, dtype=np.float64), np.arange(gh, dtype=np.float64))
    cells = np.stack([xs, ys], axis=-1)  # (gh, gw, 2) grid px
    uv = []
    for v, cam in enumerate(rig):
        image_to_grid = heatmap_affine((cam.width, cam.height), grid)
        grid_to_crop = compose_affine(heat_affines[:, v], invert_affine(image_to_grid))  # (F, 2, 3)
        uv.append(apply_affine(grid_to_crop, cells.reshape(1, -1, 2)).reshape(F, gh, gw, 2))
    uv = np.stack(uv, axis=1).reshape(F * V, gh, gw, 2)
    norm = torch.from_numpy((uv + 0.5) / h * 2 - 1).float()
    src = torch.from_numpy(np.clip(maps, 0, None)).float().reshape(F * V, J, h, h)
    out = torch.nn.functional.grid_sample(src, norm, mode="bilinear", padding_mode="zeros", align_corners=False)
    return out.reshape(F, V, J, gh, gw).numpy()


def rpsm_quality(maps_grid, cams, points, conf, rig, priors):
    """RPSM on grid heatmaps, then the label-free figures."""
    start = time.perf_counter()
    poses = estimate_psm(maps_grid, cams, priors, RpsmConfig()).joints
    report = assess(poses, points, conf, rig, joints=LIMB_JOINTS, min_confidence=MIN_CONFIDENCE)
    report["seconds_per_frame_rpsm"] = (time.perf_counter() - start) / len(maps_grid)
    window = assess(poses[HOLDOUT[0]:HOLDOUT[1] + 1], points[HOLDOUT[0]:HOLDOUT[1] + 1],
                    conf[HOLDOUT[0]:HOLDOUT[1] + 1], rig, joints=LIMB_JOINTS, min_confidence=MIN_CONFIDENCE,
                    window=(0, HOLDOUT[1] - HOLDOUT[0]))
    report["frames_30_70_only"] = {k: window[k] for k in ("reprojection_px_median", "bone_length_std_mm_median",
                                                          "loo_px_median", "pose_rate")}
    return report


def fine_tune(dataset, train_idx, seconds, lr, batch, seed):
    """Fine-tune the committed checkpoint on ``train_idx`` groups for ``seconds``; returns model and log."""
    torch.manual_seed(seed)
    model = load_checkpoint(CHECKPOINT)
    optim = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=lr)
    rng = np.random.default_rng(seed)
    start, step, log = time.perf_counter(), 0, []
    model.train()
    while time.perf_counter() - start < seconds:
        idx = torch.from_numpy(rng.choice(train_idx, size=batch, replace=False))
        items = [dataset[int(i)] for i in idx]
        images = torch.stack([it["images"] for it in items])
        target = torch.stack([it["target"] for it in items])
        weight = torch.stack([it["target_weight"] for it in items])
        before, after = forward_groups(model, images, idx, dataset)
        loss = multiview_loss(before, after, target, weight)
        optim.zero_grad()
        loss.backward()
        optim.step()
        step += 1
        if step % 20 == 0:
            log.append([step, round(time.perf_counter() - start, 1), float(loss.detach())])
            print(f"  step {step} {log[-1][1]:.0f}s loss {float(loss.detach()):.3e}", flush=True)
    return model, {"steps": step, "seconds": time.perf_counter() - start, "loss_log": log}


def summary_line(name, r):
    print(f"{name:>28}: reproj {r['reprojection_px_median']:.1f} px (f30-70 {r['reprojection_px_median_30_70']:.1f})"
          f"  bone std {r['bone_length_std_mm_median']:.1f} mm  loo {r['loo_px_median']:.1f} px"
          f"  pose rate {r['pose_rate']:.2f}", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=3.5, help="training wall-clock per variant")
    parser.add_argument("--variants", default="holdout,all")
    parser.add_argument("--threshold", type=float, default=25.0, help="pseudo-label agreement, full-res px")
    parser.add_argument("--lr", type=float, default=5e-4)
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/mvpose_real_clip_detections.npz"))
    parser.add_argument("--save", type=Path, default=None, help="folder for the fine-tuned checkpoints")
    args = parser.parse_args()
    if not VIDEO_DIR.exists():
        print(f"skipped: {VIDEO_DIR} is missing")
        return 0
    torch.set_num_threads(2)
    rig = load_shipped_rig("pose2sim_single")
    points, conf, _ = load_detections(args.cache, 100)
    F = points.shape[0]
    spec = CropSpec(input_size=128, heatmap_size=32, sigma=1.0, margin=1.25)
    labels, weights = pseudo_labels(points, conf, rig, args.threshold)
    t0 = time.perf_counter()
    images, crop_a, heat_a = crops(points, conf, spec)
    print(f"crops in {time.perf_counter() - t0:.1f}s; labelled joint-views {weights.mean():.3f}", flush=True)
    dataset = MultiViewDataset(images, crop_a, heat_a, labels, weights, np.ones_like(weights, dtype=bool), rig,
                               spec, augment=True, seed=0)
    priors = LimbPriors.default()
    maps, cams = heatmaps_and_cameras(rig, points, conf)
    grid_cams = [heatmap_camera(c, *GRID) for c in rig]
    results = {}
    results["blazepose+rpsm"] = rpsm_quality(maps, cams, points, conf, rig, priors)
    summary_line("blazepose+rpsm", results["blazepose+rpsm"])

    def evaluate(model, tag):
        before, after = network_heatmaps(model, dataset)
        for kind, m in (("single", before), ("fused", after)):
            name = f"{tag}_{kind}+rpsm"
            results[name] = rpsm_quality(to_grid(m, heat_a, rig), grid_cams, points, conf, rig, priors)
            summary_line(name, results[name])

    evaluate(load_checkpoint(CHECKPOINT), "committed")
    training = {}
    for variant in [v for v in args.variants.split(",") if v]:
        frames = np.arange(F)
        train_idx = frames if variant == "all" else frames[(frames < HOLDOUT[0]) | (frames > HOLDOUT[1])]
        print(f"variant {variant}: training on {len(train_idx)} frames for {args.minutes} min", flush=True)
        model, log = fine_tune(dataset, train_idx, args.minutes * 60, args.lr, args.batch, seed=0)
        training[variant] = {"train_frames": len(train_idx), **log}
        evaluate(model, f"adapted_{variant}")
        if args.save:
            from mvpose_ros.core.fusion.checkpoints import save_checkpoint

            save_checkpoint(args.save / f"fusion_small_pose2sim_{variant}.pt", model, {"variant": variant})
    write_result(RESULT, json_ready({
        "name": "real_clip_adapted",
        "clip": "pose2sim_single (4 views, 1080x1920, 60 fps)", "frames": F, "joints": "12 limb joints",
        "pseudo_labels": {"source": "cached BlazePose (static image mode)", "threshold_px": args.threshold,
                          "min_views": 2, "min_confidence": MIN_CONFIDENCE,
                          "labelled_share": float(weights.mean())},
        "crop": {"input_px": spec.input_size, "heatmap_px": spec.heatmap_size, "sigma": spec.sigma,
                 "margin": spec.margin, "boxes": "BlazePose keypoints (train and test)"},
        "init_checkpoint": str(CHECKPOINT.relative_to(ROOT)),
        "training": {"lr": args.lr, "batch_groups": args.batch, "torch_threads": 2, "augment": "photometric",
                     "variants": training},
        "evaluation": {"grid": list(GRID), "blazepose_sigma_px": SIGMA, "rpsm": "RpsmConfig() defaults",
                       "caveat": "no held-out real data: variant 'all' trains and tests on the same 100 frames; "
                                 "'holdout' leaves frames 30-70 out of training (see frames_30_70_only). "
                                 "Figures measure agreement with BlazePose, which also made the labels."},
        "methods": results,
    }))
    print(f"wrote {RESULT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
