"""Why the learned fusion layer does not beat epipolar Sum: one variable at a time, measured by 2D JDR.

    nice -n 10 .venv/bin/python bench/fusion_experiments.py --exp NAME [--exp NAME ...] [--work DIR]
    .venv/bin/python bench/fusion_experiments.py --list

Data as ``bench/train_small_model.py`` (training clips through the H36M rig, 4 pillars) and
``bench/eval_fusion_jdr.py`` (held-out ``h36m_S11_walking_1``, 120 groups; JDR @ 0.5 head size, pooled
over every (group, view, joint), "occluded" = joints an occluder hides in that view). The backbone is the
shipped checkpoint's (frozen) unless an experiment trains it; its heatmaps, the datasets and the
per-group Sum / Max results are cached in ``--work`` so each experiment costs only its own training.
Every run appends one record (config, steps, wall seconds, JDR all / occluded, with Single, Sum, Max
of the same groups) to ``bench/results/fusion_experiments.json``.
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
from _common import environment  # noqa: E402

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.evaluation.metrics import head_size_from_joints  # noqa: E402
from mvpose_ros.core.fusion.checkpoints import load_checkpoint  # noqa: E402
from mvpose_ros.core.fusion.fusion_layer import CrossViewFusion, SparseCrossViewFusion  # noqa: E402
from mvpose_ros.core.fusion.geometric import EpipolarFusion  # noqa: E402
from mvpose_ros.core.fusion.inputs import CropSpec  # noqa: E402
from mvpose_ros.core.heatmaps.maps import apply_affine, argmax_subpixel, invert_affine  # noqa: E402
from mvpose_ros.io.synthetic import SyntheticScene, load_motion, place_occluders  # noqa: E402
from mvpose_ros.training.dataset import MultiViewDataset  # noqa: E402
from mvpose_ros.training.fusion_fit import backbone_maps, dataset_targets, fit_fusion  # noqa: E402
from mvpose_ros.training.train import reference_cameras  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "mocap"
TRAIN_CLIPS = ("h36m_S1_posing_1", "h36m_S11_sitting_1", "cmu_131_01", "bandai_dataset-1_kick_normal_001",
               "bandai_dataset-2_run_normal_001", "bandai_dataset-2_wave-right-hand_normal_001")
HELD_OUT = "h36m_S11_walking_1"
CHECKPOINT = ROOT / "mvpose_ros" / "data" / "models" / "fusion_small_h36m.pt"
SPEC = CropSpec(input_size=128, heatmap_size=32, sigma=1.0, margin=1.25)
RESULTS = ROOT / "bench" / "results" / "fusion_experiments.json"
_FIELDS = ("images", "crop_affines", "heatmap_affines", "keypoints_2d", "weights", "visibility")


# ----------------------------------------------------------------------------- data (cached)
def _cached(path: Path, rig, build) -> MultiViewDataset:
    if path.is_file():
        with np.load(path) as z:
            return MultiViewDataset(*(z[k] for k in _FIELDS), rig, SPEC)
    data = build()
    np.savez(path, **{k: getattr(data, k) for k in _FIELDS})
    return data


def train_groups(work: Path, occluders: int = 4, per_clip: int = 120) -> MultiViewDataset:
    """The training groups of ``bench/train_small_model.py`` (``occluders`` pillars per clip)."""
    rig = load_shipped_rig("h36m_S9")

    def build() -> MultiViewDataset:
        parts = []
        for k, name in enumerate(TRAIN_CLIPS):
            motion = load_motion(SHARED / f"{name}.npz")
            scene = SyntheticScene(rig, motion, place_occluders(occluders, motion, rig, seed=k))
            stride = max(1, motion.num_frames // per_clip)
            parts.append(MultiViewDataset.from_scene(scene, scene.frame_indices(per_clip, stride), SPEC))
        return MultiViewDataset.concat(parts)

    return _cached(work / f"train_occ{occluders}.npz", rig, build)


def held_out_groups(work: Path, groups: int = 120) -> MultiViewDataset:
    """The held-out groups of ``bench/eval_fusion_jdr.py`` (H36M rig, 4 pillars, seed 100)."""
    rig = load_shipped_rig("h36m_S9")

    def build() -> MultiViewDataset:
        motion = load_motion(SHARED / f"{HELD_OUT}.npz")
        scene = SyntheticScene(rig, motion, place_occluders(4, motion, rig, seed=100))
        stride = max(1, motion.num_frames // groups)
        return MultiViewDataset.from_scene(scene, scene.frame_indices(groups, stride), SPEC)

    return _cached(work / "held_out.npz", rig, build)


def cached_maps(work: Path, name: str, backbone: torch.nn.Module, data: MultiViewDataset) -> torch.Tensor:
    path = work / f"maps_{name}.pt"
    if path.is_file():
        return torch.load(path, weights_only=True)
    maps = backbone_maps(backbone, data)
    torch.save(maps, path)
    return maps


def per_group_fusion(data: MultiViewDataset, maps: torch.Tensor, reduce: str) -> torch.Tensor:
    """Epipolar Sum / Max with each group's own crop cameras (exact geometry)."""
    fusion = EpipolarFusion(data.num_views, maps.shape[-2:], reduce=reduce)
    out = []
    with torch.no_grad():
        for i in range(len(data)):
            fusion.set_cameras(data.heatmap_cameras(i))
            out.append(fusion(maps[i:i + 1]))
    return torch.cat(out)


# ----------------------------------------------------------------------------- scoring
def scores(data: MultiViewDataset, maps: torch.Tensor) -> dict:
    """Pooled JDR over all labelled joints and over occluded ones; the per-entry hits for paired tests."""
    uv, _ = argmax_subpixel(maps.detach().numpy())
    pred = apply_affine(invert_affine(data.heatmap_affines), uv)
    truth = data.keypoints_2d
    head = head_size_from_joints(truth)
    valid = np.isfinite(truth).all(-1) & np.isfinite(head)[..., None]
    hidden = valid & ~data.visibility
    hit = np.nan_to_num(np.linalg.norm(pred - truth, axis=-1), nan=np.inf) <= 0.5 * head[..., None]
    return {"all": round(float(hit[valid].mean()), 4), "occluded": round(float(hit[hidden].mean()), 4),
            "occluded_entries": int(hidden.sum())}


def fuse_all(layer: torch.nn.Module, maps: torch.Tensor, affines: np.ndarray, batch: int = 16) -> torch.Tensor:
    """A fusion layer over every group (a region layer also takes each group's heatmap affines)."""
    from mvpose_ros.core.fusion.region_fusion import RegionCrossViewFusion

    with torch.no_grad():
        return torch.cat([layer(maps[k:k + batch], affines[k:k + batch]) if isinstance(layer, RegionCrossViewFusion)
                          else layer(maps[k:k + batch]) for k in range(0, len(maps), batch)])


# ----------------------------------------------------------------------------- experiments
def dense_layer(train: MultiViewDataset, init: str, combination: str) -> CrossViewFusion:
    cams = reference_cameras(train)
    if init == "sum":
        return CrossViewFusion.from_geometry(cams, "sum", combination=combination)
    return CrossViewFusion(train.num_views, (SPEC.heatmap_size,) * 2, combination=combination, init=init)


def sparse_layer(train: MultiViewDataset, band_px: float, init: str, combination: str) -> SparseCrossViewFusion:
    return SparseCrossViewFusion.from_geometry(reference_cameras(train), band_px=band_px,
                                               init="epipolar" if init == "sum" else "zeros",
                                               combination=combination)


#: name -> experiment settings (one variable changed at a time from "dense_sum_init").
EXPERIMENTS: dict[str, dict] = {
    "dense_official_100": {"layer": "dense", "init": "sum", "combination": "learned", "steps": 100, "lr": 1e-4,
                           "batch": 2, "loss": "mse", "note": "today's stage 3 recipe (fusion only)"},
    "dense_sum_init_0": {"layer": "dense", "init": "sum", "combination": "learned", "steps": 0, "lr": 1e-4,
                         "batch": 4, "loss": "mse", "note": "the Sum operator of the mean crop, untrained"},
    "dense_sum_init": {"layer": "dense", "init": "sum", "combination": "learned", "steps": 600, "lr": 1e-4,
                       "batch": 4, "loss": "mse"},
    "dense_zero_init": {"layer": "dense", "init": "zeros", "combination": "learned", "steps": 600, "lr": 1e-4,
                        "batch": 4, "loss": "mse"},
    "dense_uniform_init": {"layer": "dense", "init": "uniform", "combination": "learned", "steps": 600,
                           "lr": 1e-4, "batch": 4, "loss": "mse"},
    "dense_sum_lr1e-3": {"layer": "dense", "init": "sum", "combination": "learned", "steps": 600, "lr": 1e-3,
                         "batch": 4, "loss": "mse"},
    "dense_sum_lr1e-5": {"layer": "dense", "init": "sum", "combination": "learned", "steps": 600, "lr": 1e-5,
                         "batch": 4, "loss": "mse"},
    "dense_sum_fixedmix": {"layer": "dense", "init": "sum", "combination": "fixed", "steps": 600, "lr": 1e-4,
                           "batch": 4, "loss": "mse"},
    "dense_sum_softmax": {"layer": "dense", "init": "sum", "combination": "learned", "steps": 600, "lr": 1e-4,
                          "batch": 4, "loss": "softmax"},
    "dense_sum_occ8": {"layer": "dense", "init": "sum", "combination": "learned", "steps": 600, "lr": 1e-4,
                       "batch": 4, "loss": "mse", "occluders": 8},
    "joint_dense_sum": {"layer": "joint", "fusion": {"kind": "dense", "init": "geometry", "combination": "learned",
                                                     "reduce": "sum"},
                        "steps": 600, "lr": 1e-4, "batch": 2, "loss_before": 1.0, "loss_after": 1.0,
                        "note": "backbone and fusion trained together from the shipped backbone"},
    "joint_none_control": {"layer": "joint", "fusion": {"kind": "none"}, "steps": 600, "lr": 1e-4, "batch": 2,
                           "loss_before": 1.0, "loss_after": 0.0,
                           "note": "control: the backbone alone, same steps (Sum/Max of it are the baselines)"},
    "adapt_pose2sim": {"layer": "adapt", "clip": "h36m_S1_posing_1", "frames": 120, "frame_stride": 1,
                       "boxes": "full", "steps": 600, "lr": 1e-4, "batch": 4, "fusion_layer": "dense", "loss": "mse",
                       "note": "mvpose adapt on a rendered Pose2Sim-rig recording; unseen-rig held-out score"},
    "region_sum_init_0": {"layer": "region", "grid": 32, "combination": "learned", "steps": 0, "lr": 1e-4,
                          "batch": 4, "loss": "mse", "note": "Sum operator on fixed region grids, untrained"},
    "region_sum_softmax": {"layer": "region", "grid": 32, "combination": "learned", "steps": 600, "lr": 1e-4,
                           "batch": 4, "loss": "softmax"},
    "region_sparse48_init_0": {"layer": "region", "grid": 48, "band_px": 2.0, "combination": "learned",
                               "steps": 0, "lr": 1e-4, "batch": 4, "loss": "mse"},
    "region_sparse48_softmax": {"layer": "region", "grid": 48, "band_px": 2.0, "combination": "learned",
                                "steps": 600, "lr": 1e-4, "batch": 4, "loss": "softmax"},
    "region_sparse48_softmax_lr1e-3": {"layer": "region", "grid": 48, "band_px": 2.0, "combination": "learned",
                                       "steps": 600, "lr": 1e-3, "batch": 4, "loss": "softmax"},
    "region_sum_mse": {"layer": "region", "grid": 32, "combination": "learned", "steps": 600, "lr": 1e-4,
                       "batch": 4, "loss": "mse"},
    "adapt_pose2sim_kpboxes": {"layer": "adapt", "clip": "h36m_S1_posing_1", "frames": 120, "frame_stride": 1,
                               "boxes": "keypoints", "steps": 600, "lr": 1e-4, "batch": 4,
                               "fusion_layer": "region", "grid": 48, "band_px": 2.0, "loss": "softmax",
                               "note": "as adapt_pose2sim, person crops from the bag's 2D topics (a stand-in "
                                       "for a person detector); labels still from multi-view agreement only"},
    "adapt_pose2sim_full_region": {"layer": "adapt", "clip": "h36m_S1_posing_1", "frames": 120, "frame_stride": 1,
                                   "boxes": "full", "steps": 600, "lr": 1e-4, "batch": 4, "fusion_layer": "region",
                                   "grid": 48, "band_px": 2.0, "loss": "softmax",
                                   "note": "mvpose adapt defaults: images and calibration only"},
    "sparse_band2_sum_init": {"layer": "sparse", "band_px": 2.0, "init": "sum", "combination": "learned",
                              "steps": 600, "lr": 1e-4, "batch": 4, "loss": "mse"},
}


def run_experiment(name: str, work: Path) -> dict:
    cfg = {"layer": "dense", "occluders": 4, **EXPERIMENTS[name]}
    if cfg["layer"] == "adapt":
        return adapt_experiment(name, cfg, work)
    t0 = time.perf_counter()
    model = load_checkpoint(CHECKPOINT)
    train = train_groups(work, cfg["occluders"])
    test = held_out_groups(work)
    train_maps = cached_maps(work, f"train_occ{cfg['occluders']}", model.backbone, train)
    test_maps = cached_maps(work, "held_out", model.backbone, test)
    baselines = {}
    for reduce in ("sum", "max"):
        path = work / f"held_out_{reduce}.pt"
        if not path.is_file():
            torch.save(per_group_fusion(test, test_maps, reduce), path)
        baselines[reduce.capitalize()] = scores(test, torch.load(path, weights_only=True))
    baselines["Single"] = scores(test, test_maps)
    targets, weights = dataset_targets(train)
    prep_s = time.perf_counter() - t0
    if cfg["layer"] == "joint":
        return joint_experiment(name, cfg, work, train, test, baselines, t0)
    affines = None
    if cfg["layer"] == "region":
        from mvpose_ros.core.fusion.region_fusion import RegionCrossViewFusion, region_affines_from_crops

        regions = region_affines_from_crops(train.heatmap_affines, SPEC.heatmap_size, cfg["grid"])
        layer = RegionCrossViewFusion.from_geometry(list(train.rigs[0]), regions, SPEC.heatmap_size, cfg["grid"],
                                                    cfg.get("band_px"), combination=cfg["combination"])
        affines = train.heatmap_affines
    elif cfg["layer"] == "dense":
        layer = dense_layer(train, cfg["init"], cfg["combination"])
    else:
        layer = sparse_layer(train, cfg["band_px"], cfg["init"], cfg["combination"])
    fit = None
    if cfg["steps"] > 0:
        fit = fit_fusion(layer, train_maps, targets, weights, cfg["steps"], cfg["lr"], cfg["batch"], cfg["loss"],
                         affines=affines)
    learned = scores(test, fuse_all(layer, test_maps, test.heatmap_affines))
    record = {"name": name, "config": cfg, "train_groups": len(train), "test_groups": len(test),
              "train_s": round(fit.seconds, 1) if fit else 0.0, "prep_s": round(prep_s, 1),
              "losses": [round(v, 6) for v in fit.losses][::max(1, len(fit.losses) // 8)] if fit else [],
              "learned": learned, "baselines": baselines, **environment()}
    print(f"{name}: learned all {learned['all']:.3f} occ {learned['occluded']:.3f} | Sum "
          f"{baselines['Sum']['all']:.3f}/{baselines['Sum']['occluded']:.3f} Single "
          f"{baselines['Single']['all']:.3f}/{baselines['Single']['occluded']:.3f} "
          f"({record['train_s']} s train)", flush=True)
    return record


def joint_experiment(name: str, cfg: dict, work: Path, train: MultiViewDataset, test: MultiViewDataset,
                     baselines: dict, t0: float) -> dict:
    """Backbone and fusion trained end to end (``training.train``); baselines recomputed on the new backbone."""
    from mvpose_ros.training.train import train as train_model
    from mvpose_ros.training.train import validate_config

    out = work / name
    run_cfg = validate_config({
        "output_dir": str(out), "seed": 0, "threads": 1, "log_every": 100,
        "data": {"source": "synthetic", "motions": ["(in memory)"], "input_size": SPEC.input_size,
                 "heatmap_size": SPEC.heatmap_size, "sigma": SPEC.sigma, "margin": SPEC.margin},
        "model": {"backbone": read_backbone_config(), "fusion": cfg["fusion"], "init_checkpoint": str(CHECKPOINT),
                  "freeze_backbone": False},
        "optim": {"lr": cfg["lr"], "epochs": 1, "lr_steps": [], "batch_size": cfg["batch"],
                  "max_steps_per_epoch": cfg["steps"], "loss_before": cfg["loss_before"],
                  "loss_after": cfg["loss_after"]},
    })
    result = train_model(run_cfg, dataset=train, progress=False)
    model = load_checkpoint(out / "model.pt")
    maps = backbone_maps(model.backbone, test)
    new = {"Single": scores(test, maps), "Sum": scores(test, per_group_fusion(test, maps, "sum")),
           "Max": scores(test, per_group_fusion(test, maps, "max"))}
    learned = None
    if model.fusion is not None:
        with torch.no_grad():
            learned = scores(test, torch.cat([model.fusion(maps[k:k + 16]) for k in range(0, len(maps), 16)]))
    record = {"name": name, "config": cfg, "train_groups": len(train), "test_groups": len(test),
              "train_s": round(result.seconds, 1), "prep_s": round(time.perf_counter() - t0 - result.seconds, 1),
              "final_loss": result.final_loss, "learned": learned, "baselines": baselines,
              "baselines_on_trained_backbone": new, **environment()}
    print(f"{name}: learned {learned} | new backbone {new} | shipped {baselines} ({record['train_s']} s)", flush=True)
    return record


def unseen_groups(work: Path, groups: int = 120) -> MultiViewDataset:
    """The unseen-rig groups of ``bench/eval_fusion_jdr.py`` (Pose2Sim rig, held-out clip walked in place)."""
    from eval_fusion_jdr import in_place, rig_centre

    rig = load_shipped_rig("pose2sim_single")

    def build() -> MultiViewDataset:
        walk = in_place(load_motion(SHARED / f"{HELD_OUT}.npz"), rig_centre(rig))
        scene = SyntheticScene(rig, walk, place_occluders(4, walk, rig, seed=101))
        stride = max(1, walk.num_frames // groups)
        return MultiViewDataset.from_scene(scene, scene.frame_indices(groups, stride), SPEC)

    return _cached(work / "unseen.npz", rig, build)


def adapt_experiment(name: str, cfg: dict, work: Path) -> dict:
    """``mvpose adapt`` on a rendered recording of the unseen rig (a training clip), scored on the held-out clip."""
    from eval_fusion_jdr import in_place, rig_centre

    from mvpose_ros.io.synthetic import write_synthetic_bag
    from mvpose_ros.training.adapt import adapt_rig

    rig = load_shipped_rig("pose2sim_single")
    bag = work / f"recording_{cfg['clip']}_{cfg['frames']}.bag"
    tick = time.perf_counter()
    if not bag.exists():
        clip = in_place(load_motion(SHARED / f"{cfg['clip']}.npz"), rig_centre(rig))
        scene = SyntheticScene(rig, clip, place_occluders(4, clip, rig, seed=7))
        write_synthetic_bag(bag, scene, num_frames=cfg["frames"], stride=max(1, clip.num_frames // cfg["frames"]))
    render_s = time.perf_counter() - tick
    result = adapt_rig(bag, work / f"{name}.pt", CHECKPOINT, boxes=cfg["boxes"], frame_stride=cfg["frame_stride"],
                       steps=cfg["steps"], lr=cfg["lr"], batch=cfg["batch"], threads=1, layer=cfg["fusion_layer"],
                       grid=cfg.get("grid", 48), band_px=cfg.get("band_px", 2.0), loss=cfg["loss"])
    model = load_checkpoint(work / f"{name}.pt")
    test = unseen_groups(work)
    maps = cached_maps(work, "unseen", model.backbone, test)
    baselines = {"Single": scores(test, maps)}
    for reduce in ("sum", "max"):
        path = work / f"unseen_{reduce}.pt"
        if not path.is_file():
            torch.save(per_group_fusion(test, maps, reduce), path)
        baselines[reduce.capitalize()] = scores(test, torch.load(path, weights_only=True))
    with torch.no_grad():
        learned = scores(test, fuse_all(model.fusion, maps, test.heatmap_affines))
    labels = np.load(result.labels)
    from mvpose_ros.io.bag_reader import BagReader

    tick = time.perf_counter()
    with BagReader(bag) as reader:
        truth = {int(f.stamp_ns): f.keypoints_2d for f in reader.frames()}  # images never touched: not decoded
    read_ms = 1000 * (time.perf_counter() - tick) / len(truth)
    gt = np.stack([truth[int(s)] for s in labels["stamps_ns"]])
    kept = labels["weights"] > 0
    label_error = np.linalg.norm(labels["keypoints_2d"] - gt, axis=-1)[kept]
    record = {"name": name, "config": cfg, "rig": "pose2sim_single", "test_groups": len(test),
              "render_s": round(render_s, 1), "harvest_s": round(result.harvest_s, 1),
              "maps_s": round(result.maps_s, 1), "train_s": round(result.fit_s, 1),
              "frames_labelled": result.frames_labelled, "rejected_share": round(result.rejected_share, 3),
              "label_weights_mean": float(labels["weights"].mean()),
              "kept_labels_within_20px": round(float(np.mean(label_error < 20.0)), 3),
              "kept_label_error_median_px": round(float(np.median(label_error)), 1),
              "read_ms_per_frame_undecoded": round(read_ms, 1),
              "harvest_ms_per_frame": round(1000 * result.harvest_s / result.frames_labelled, 1),
              "learned": learned, "baselines": baselines, **environment()}
    print(f"{name}: adapted all {learned['all']:.3f} occ {learned['occluded']:.3f} | {baselines} "
          f"(harvest {result.harvest_s:.0f} s, maps {result.maps_s:.0f} s, fit {result.fit_s:.0f} s)", flush=True)
    return record


def read_backbone_config() -> dict:
    from mvpose_ros.core.fusion.checkpoints import read_checkpoint

    return dict(read_checkpoint(CHECKPOINT)["config"]["backbone"])


def _write(update: dict, path: Path = RESULTS) -> None:
    doc = json.loads(path.read_text()) if path.is_file() else {"runs": []}
    doc.update({"metric": "2D JDR @ 0.5 head size, pooled; held-out h36m_S11_walking_1, H36M rig (adapt_*: "
                          "the same clip walked in place through the unseen Pose2Sim rig)",
                "script": "bench/fusion_experiments.py"}, **update)
    path.write_text(json.dumps(doc, indent=1) + "\n")


def append(record: dict, path: Path = RESULTS) -> None:
    runs = json.loads(path.read_text())["runs"] if path.is_file() else []
    _write({"runs": [r for r in runs if r["name"] != record["name"]] + [record]}, path)


def diagnose(work: Path) -> dict:
    """Why fusion has little to gain here: how far held-out crops move, and which errors other views can fix."""
    train, test = train_groups(work), held_out_groups(work)
    ref = train.heatmap_affines.mean(axis=0)
    mid = (SPEC.heatmap_size - 1) / 2
    out = {}
    for name, data in (("train", train), ("held_out", test)):
        grid_mid = np.full(data.heatmap_affines.shape[:2] + (1, 2), mid)
        centre = apply_affine(invert_affine(data.heatmap_affines), grid_mid)
        on_ref = np.stack([apply_affine(ref[v], centre[:, v]) for v in range(data.num_views)], axis=1)[..., 0, :]
        shift = np.linalg.norm(on_ref - mid, axis=-1)
        out[f"{name}_crop_shift_px"] = {"median": round(float(np.median(shift)), 1),
                                        "p90": round(float(np.percentile(shift, 90)), 1)}
    maps = torch.load(work / "maps_held_out.pt", weights_only=True)
    fused = torch.load(work / "held_out_sum.pt", weights_only=True)
    truth = test.keypoints_2d
    head = head_size_from_joints(truth)
    valid = np.isfinite(truth).all(-1) & np.isfinite(head)[..., None]

    def hits(m: torch.Tensor) -> np.ndarray:
        uv, _ = argmax_subpixel(m.numpy())
        pred = apply_affine(invert_affine(test.heatmap_affines), uv)
        return np.nan_to_num(np.linalg.norm(pred - truth, axis=-1), nan=np.inf) <= 0.5 * head[..., None]

    single, summed = hits(maps), hits(fused)
    others = single.sum(axis=1, keepdims=True) - single  # other views whose own peak is right
    for name, mask in (("all", valid), ("occluded", valid & ~test.visibility)):
        out[f"by_other_views_right_{name}"] = {
            str(k): {"entries": int((mask & (others == k)).sum()),
                     "single": round(float(single[mask & (others == k)].mean()), 3),
                     "sum": round(float(summed[mask & (others == k)].mean()), 3)} for k in range(test.num_views)}
    from mvpose_ros.core.fusion.region_fusion import RegionCrossViewFusion, region_affines_from_crops

    regions = region_affines_from_crops(train.heatmap_affines, SPEC.heatmap_size, 48)
    region = RegionCrossViewFusion.from_geometry(list(train.rigs[0]), regions, SPEC.heatmap_size, 48, 2.0)
    out["region48_band2"] = {"weights": region.inner.nnz,
                             "region_side_px": np.round(48 / np.abs(regions[:, 0, 0])).tolist(),
                             "median_crop_side_px": np.round(np.median(
                                 SPEC.input_size / np.abs(train.crop_affines[..., 0, 0]), axis=0)).tolist()}
    out["single_jdr_per_joint"] = [round(float(single[..., j][valid[..., j]].mean()), 3)
                                   for j in range(test.num_joints)]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--exp", action="append", default=[], help="experiment name (repeatable)")
    parser.add_argument("--work", default="/tmp/mvpose_fusion_exp", help="cache folder")
    parser.add_argument("--list", action="store_true", help="print the experiment names")
    parser.add_argument("--diagnose", action="store_true", help="crop shifts and fixable errors -> 'diagnostics'")
    args = parser.parse_args()
    if args.list:
        print("\n".join(EXPERIMENTS))
        return
    torch.set_num_threads(1)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    if args.diagnose:
        _write({"diagnostics": diagnose(work)})
    for name in args.exp:
        append(run_experiment(name, work))


if __name__ == "__main__":
    main()
