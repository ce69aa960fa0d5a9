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

``estimate_psm`` is called once per condition over all clips without a ``LimbTracker`` (it then makes one
for the call, which restarts where the skeleton changes); ``grid3_t10_one_frame_per_call`` calls it frame
by frame (the priors only), ``grid3_t10_tracker_per_clip`` with one tracker per clip (as the product paths).

Limb priors: H36M training subjects (S1, S5, S7, S8; the shared file has no S6) from the bone-length
file, never the test subjects. The H36M clips carry S1's bone lengths (a training subject), so for them
the prior is close; the CMU and Bandai skeletons differ from H36M's by a few cm.

Run: ``.venv/bin/python bench/bench_rpsm_accuracy.py --suite paper [--per-clip 60]``. Writes
``bench/results/rpsm_accuracy.json``.

Detector suite (the default, issue 15): the same clips (20 frames each) through the H36M S11 cameras
with detector-like 2D noise (``rpsm_scene.detections``: Gaussian 3-5 px, 5 % outliers of 20-80 px,
left/right swaps in one view in 5 % of frames, one view missing in 2 %), rendered at 64 / 128 / 256 px
with sigma 1-3 heatmap px (``ROWS``), plus noise-free and Gaussian-only rows; MPJPE of triangulation,
robust triangulation, and the PSM / RPSM of acb2ad8 and of this commit (one ``LimbTracker`` per clip).
Per-joint rows (``per_joint_detections``): 2D noise that differs per joint, view and frame, occluded
(view, joint) entries and joints seen by one view, with confidences blind to the error or following it;
there the std has errors to rank. ``rpsm_std_calibration`` scores the RPSM's per-joint std on every row,
for each of ``STD_VARIANTS`` (the curvature alone = the std before issue 15 item 5, each added term, all).
Run: ``.venv/bin/python bench/bench_rpsm_accuracy.py [--reuse-acb2ad8 bench/results/
rpsm_accuracy_detector_acb2ad8.json]`` (a few minutes; the acb2ad8 columns take most of it). Writes
``bench/results/rpsm_accuracy_detector.json``.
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
from mvpose_ros.core.pose3d import pictorial, uncertainty  # noqa: E402
from mvpose_ros.core.pose3d.limb_online import LimbTracker  # noqa: E402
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


def _call_patterns(maps, to_heatmap, rig, priors, bounds) -> dict[str, np.ndarray]:
    """The default RPSM called as other callers do: one frame per call without a tracker (the priors only),
    and one ``LimbTracker`` per clip (one person) as ``mvpose lift`` / ``eval`` / rpsm_node keep one.
    """
    frame_calls = np.stack([estimate_psm(maps[i], HeatmapViews.from_rig(rig, to_heatmap[i]), priors).joints
                            for i in range(len(maps))])
    per_clip = np.concatenate([estimate_psm(maps[a:b], HeatmapViews.from_rig(rig, to_heatmap[a:b]), priors,
                                            tracker=LimbTracker(priors)).joints
                               for a, b in zip(bounds[:-1], bounds[1:])])
    return {"grid3_t10_one_frame_per_call": frame_calls, "grid3_t10_tracker_per_clip": per_clip}


def paper_suite(args: argparse.Namespace) -> None:
    """The Table 2 suite of the module docstring (``--suite paper``)."""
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
        estimates.update(_call_patterns(maps, views.to_heatmap, rig, priors, bounds))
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
    out = args.out or str(scene.RESULTS / "rpsm_accuracy.json")
    Path(out).write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {out}")


# ------------------------------------------------------------------ detector suite (issue 15, item 7)
#: Noise conditions of the detector suite: keyword arguments of ``rpsm_scene.detections``.
NOISE = {
    "clean": {"noise_px": (0.0, 0.0), "outlier_rate": 0.0, "swap_rate": 0.0, "missing_rate": 0.0},
    "gaussian": {"outlier_rate": 0.0, "swap_rate": 0.0, "missing_rate": 0.0},
    "detector": {},
}
#: Per-joint 2D noise scale of the per-joint cases (H36M17 order): a detector is surest of the torso and
#: least sure of wrists and ankles.
JOINT_NOISE_SCALE = np.array([0.7, 0.8, 1.2, 1.8, 0.8, 1.2, 1.8, 0.6, 0.6, 0.8, 1.0, 0.9, 1.4, 2.2, 0.9, 1.4, 2.2])


def per_joint_detections(truth: np.ndarray, seed: int, informative: bool = False, occluded_rate: float = 0.1,
                         single_view_rate: float = 0.05, **detector) -> scene.Detections:
    """Detector-like 2D noise whose size differs per joint and view, so a per-joint std has errors to rank.

    Outliers, swaps and missing views as ``rpsm_scene.detections`` (its keyword arguments in ``detector``),
    then each (frame, view, joint) gets its own Gaussian std: U(2, 4) px per frame and view, times the joint's
    ``JOINT_NOISE_SCALE``, times a log-normal factor (sigma 0.5). A fraction ``occluded_rate`` of the (view,
    joint) entries is occluded (no peak: that view is out for that joint), and in a fraction
    ``single_view_rate`` of the frames one joint is seen by one view only. Confidences: U(0.5, 1) independent
    of the error, or with ``informative`` 2 px / the entry's std (clipped to [0.2, 1], times U(0.9, 1)): a
    detector that knows which joints it is unsure of (but not its outliers).
    """
    base = scene.detections(truth, seed, noise_px=(0.0, 0.0), **detector)
    rng = np.random.default_rng(seed + 1)
    F, V, J = truth.shape[:3]
    entry_std = rng.uniform(2.0, 4.0, (F, V, 1)) * JOINT_NOISE_SCALE * rng.lognormal(0.0, 0.5, (F, V, J))
    uv = base.uv + rng.normal(size=truth.shape) * entry_std[..., None]
    occluded = rng.random((F, V, J)) < occluded_rate
    frames = np.flatnonzero(rng.random(F) < single_view_rate)
    joint, seen = rng.integers(0, J, len(frames)), rng.integers(0, V, len(frames))
    occluded[frames, :, joint] = True
    occluded[frames, seen, joint] = False
    gone = occluded | base.missing[..., None]
    uv[gone] = np.nan
    if informative:
        confidence = np.clip(2.0 / entry_std, 0.2, 1.0) * rng.uniform(0.9, 1.0, (F, V, J))
    else:
        confidence = rng.uniform(0.5, 1.0, size=(F, V, J))
    return scene.Detections(uv, np.where(gone, 0.0, confidence), base.outlier & ~gone, base.swapped, base.missing)


#: (condition, heatmap size, sigma in heatmap px). Same image footprint: 64/1 ~ 128/2, 128/1 ~ 256/2.
ROWS = (("clean", 64, 2.0), ("clean", 256, 2.0), ("clean", 256, 1.0),
        ("gaussian", 64, 2.0), ("gaussian", 128, 2.0), ("gaussian", 256, 1.0),
        ("detector", 64, 1.0), ("detector", 64, 2.0), ("detector", 64, 3.0),
        ("detector", 128, 1.0), ("detector", 128, 2.0), ("detector", 128, 3.0),
        ("detector", 256, 1.0), ("detector", 256, 2.0), ("detector", 256, 3.0),
        ("per_joint", 64, 2.0), ("per_joint", 256, 1.0),
        ("per_joint_confidence", 64, 2.0), ("per_joint_confidence", 256, 1.0))
#: Conditions drawn by ``per_joint_detections`` (informative confidences or not) instead of ``NOISE``.
PER_JOINT = {"per_joint": False, "per_joint_confidence": True}
#: The RPSM's per-joint std with some of ``uncertainty.PARTS``: "curvature" is the std before them,
#: "default" what ``estimate_psm`` returns.
STD_VARIANTS = {"curvature": (), "a_posteriori": ("a_posteriori",), "rejected_views": ("rejected_views",),
                "limb_ridge": ("limb_ridge",), "a_posteriori_rejected_views": ("a_posteriori", "rejected_views"),
                "default": uncertainty.PARTS}
CHUNK = 20  # frames rendered at once (256 px maps: 18 MB per frame)


def _methods(rig, priors, legacy) -> dict:
    """Method name -> f(maps (F, V, J, S, S), to_heatmap (F, V, 2, 3)[, tracker]) -> (F, J, 3) metres."""
    from mvpose_ros.core.geometry.triangulation import triangulate_robust

    def peaks(maps, to_heatmap):
        uv, peak = argmax_subpixel(maps)
        return apply_affine(invert_affine(to_heatmap), uv), peak

    def robust(maps, to_heatmap):
        uv, peak = peaks(maps, to_heatmap)
        return triangulate_robust(uv, rig, peak)[0]

    def new(passes):
        def run(maps, to_heatmap, tracker):
            config, views = (RpsmConfig() if passes else RpsmConfig(passes=0)), HeatmapViews.from_rig(rig, to_heatmap)
            if not passes:  # the PSM: no std variants
                return estimate_psm(maps, views, priors, config, tracker=tracker).joints
            with _StdVariants(maps.shape[:3:2]) as variants:  # (F, J)
                result = estimate_psm(maps, views, priors, config, tracker=tracker)
            run.std = result.std  # the last call's per-joint std, for the calibration check
            known = np.isfinite(result.std)  # NaN for a joint no view saw and for a frame without a root
            run.std_variants = {name: np.where(known, std, np.nan) for name, std in variants.std.items()}
            if not np.allclose(variants.std["default"][known], result.std[known]):
                raise SystemExit("the recorded default std differs from estimate_psm's: pictorial's call changed")
            return result.joints
        run.tracked = True  # one LimbTracker per clip (one person), kept across its chunks
        return run

    def old(passes):
        def run(maps, to_heatmap):
            config = legacy.RpsmConfig() if passes else legacy.RpsmConfig(passes=0)
            views = legacy_views.HeatmapViews.from_rig(rig, to_heatmap)
            return legacy.estimate_psm(maps, views, priors.lengths, config).joints
        return run

    import legacy_rpsm

    legacy_views = legacy_rpsm.views()
    def plain(maps, to_heatmap):
        uv, peak = peaks(maps, to_heatmap)
        return triangulate(uv, rig, peak)

    return {"triangulation": plain,
            "robust_triangulation": robust, "psm_acb2ad8": old(False), "rpsm_acb2ad8": old(True),
            "psm": new(False), "rpsm": new(True)}


class _StdVariants:
    """Records ``STD_VARIANTS`` of every ``joint_std`` call an ``estimate_psm`` call makes (the bench swaps
    pictorial's reference for the time of one call); ``std[name]`` (F, J) metres, NaN where not solved.
    """

    seconds = dict.fromkeys(STD_VARIANTS, 0.0)  # time in joint_std per variant, over every instance
    calls = 0

    def __init__(self, shape: tuple[int, int]) -> None:
        self.std = {name: np.full(shape, np.nan) for name in STD_VARIANTS}

    def __enter__(self) -> _StdVariants:
        self._saved = pictorial.joint_std

        def record(views, frames, joints, unary, uv, skeleton, limb_std):
            _StdVariants.calls += 1
            order = list(STD_VARIANTS.items())
            shift = _StdVariants.calls % len(order)  # each variant first in turn: the first call pays cold caches
            for name, parts in order[shift:] + order[:shift]:
                begin = time.perf_counter()
                self.std[name][frames] = uncertainty.joint_std(views, frames, joints, unary, uv, skeleton, limb_std,
                                                               parts)
                _StdVariants.seconds[name] += time.perf_counter() - begin
            return self._saved(views, frames, joints, unary, uv, skeleton, limb_std)

        pictorial.joint_std = record
        return self

    def __exit__(self, *exc) -> None:
        pictorial.joint_std = self._saved


def _ranks(x: np.ndarray) -> np.ndarray:
    return np.argsort(np.argsort(x, axis=-1), axis=-1).astype(np.float64)


def _spearman_per_frame(error: np.ndarray, std: np.ndarray) -> float:
    """Mean over frames of the rank correlation of std and error over that frame's joints (does it say which
    joints of a pose are worse); frames with fewer than 4 finite joints or a constant std are left out.
    """
    values = []
    for e, s in zip(error, std):
        ok = np.isfinite(e) & np.isfinite(s)
        if ok.sum() >= 4 and np.ptp(s[ok]) > 0 and np.ptp(e[ok]) > 0:
            values.append(np.corrcoef(_ranks(e[ok]), _ranks(s[ok]))[0, 1])
    return float(np.mean(values)) if values else float("nan")


#: Quantiles of chi^2 with 3 degrees of freedom: |error|^2 / std^2 of a calibrated isotropic Gaussian.
_CHI2_3 = {"median": 2.366, "68": 3.527, "95": 7.815}


def _std_calibration(joints: np.ndarray, std: np.ndarray, poses: np.ndarray) -> dict:
    """How the RPSM's per-joint std matches its errors. Scale: RMS error over sqrt(3) RMS std and the median
    of |e|^2 / std^2 over chi^2_3's (1: calibrated), the share of errors inside the 68 % / 95 % spheres,
    RMS error over sqrt(3) RMS std per fifth of the std (a std that ranks has them near 1 throughout and
    rising errors). Ranking: Spearman of std and error pooled over all (frame, joint) entries, and per frame
    over its joints.
    """
    error = np.linalg.norm(joints - poses, axis=-1)
    ok = np.isfinite(error) & np.isfinite(std)
    if not np.any(ok):
        return {}
    e, s = error[ok], std[ok]
    z2 = (e / np.maximum(s, 1e-12)) ** 2
    ratio = np.sqrt(np.mean(e ** 2)) / (np.sqrt(3) * np.sqrt(np.mean(s ** 2)))
    fifth = np.minimum((5 * _ranks(s) / len(s)).astype(int), 4)
    return {"rms_error_over_sqrt3_rms_std": round(float(ratio), 2),
            "median_z2_over_chi2_median": round(float(np.median(z2) / _CHI2_3["median"]), 2),
            "inside_68": round(float(np.mean(z2 < _CHI2_3["68"])), 3),
            "inside_95": round(float(np.mean(z2 < _CHI2_3["95"])), 3),
            "spearman_std_error": round(float(np.corrcoef(_ranks(e), _ranks(s))[0, 1]), 3),
            "spearman_per_frame": round(_spearman_per_frame(np.where(ok, error, np.nan), np.where(ok, std, np.nan)), 3),
            "mean_std_mm": round(1000 * float(np.mean(s)), 1),
            "by_std_fifth": {"rms_error_mm": [round(1000 * float(np.sqrt(np.mean(e[fifth == q] ** 2))), 1)
                                              for q in range(5)],
                             "sqrt3_rms_std_mm": [round(1000 * float(np.sqrt(3 * np.mean(s[fifth == q] ** 2))), 1)
                                                  for q in range(5)]}}


def detector_suite(args: argparse.Namespace) -> None:
    """Real mocap, real H36M cameras, detector-like 2D noise, heatmaps of 64/128/256 px (issue 15, item 7)."""
    import legacy_rpsm

    rig = scene.load_rig("S11")
    clips = scene.load_clips(rig, args.per_clip)
    poses = np.concatenate(list(clips.values()))
    views = scene.crops(rig, poses, seed=1)
    priors = LimbPriors.from_bone_length_file(scene.BONES_JSON)
    methods = _methods(rig, priors, legacy_rpsm.pictorial())
    reused = {}
    if args.reuse_acb2ad8:  # acb2ad8's columns from an earlier run of the same rows, seeds and frames
        earlier = json.loads(Path(args.reuse_acb2ad8).read_text())
        if earlier["frames"] != len(poses) or earlier["clips"] != {n: len(c) for n, c in clips.items()}:
            raise SystemExit(f"{args.reuse_acb2ad8} was run on other frames: run without --reuse-acb2ad8")
        reused = {row: {k: v for k, v in values.items() if k.endswith("acb2ad8")}
                  for row, values in earlier["mpjpe_mm"].items()}
        methods = {k: v for k, v in methods.items() if not k.endswith("acb2ad8")}
    if args.methods:
        methods = {k: v for k, v in methods.items() if k in args.methods.split(",")}
    detections = {c: scene.detections(views.uv, seed=7, **kw) for c, kw in NOISE.items()}
    detections.update({c: per_joint_detections(views.uv, seed=7, informative=v) for c, v in PER_JOINT.items()})
    bounds = np.cumsum([0] + [len(c) for c in clips.values()])
    table, seconds, calibration = {}, {}, {}
    rows = [r for r in ROWS if not args.conditions or r[0] in args.conditions.split(",")]
    for condition, size, sigma in rows:
        row = f"{condition}_{size}px_sigma{sigma:g}"
        det, to_heatmap = detections[condition], views.at(size)
        estimates = {name: np.full(poses.shape, np.nan) for name in methods}
        std = {name: np.full(poses.shape[:2], np.nan) for name in STD_VARIANTS}
        spent = dict.fromkeys(methods, 0.0)
        for first, end in zip(bounds[:-1], bounds[1:]):  # clip by clip: each is one person
            trackers = {name: LimbTracker(priors) for name, run in methods.items() if getattr(run, "tracked", False)}
            for start in range(first, end, CHUNK):
                idx = np.arange(start, min(end, start + CHUNK))
                maps = scene.render_detections(
                    scene.Detections(*(a[idx] for a in (det.uv, det.confidence, det.outlier, det.swapped,
                                                        det.missing))), to_heatmap[idx], size, sigma)
                for name, run in methods.items():
                    begin = time.perf_counter()
                    args_ = (maps, to_heatmap[idx]) + ((trackers[name],) if name in trackers else ())
                    estimates[name][idx] = run(*args_)
                    spent[name] += time.perf_counter() - begin
                    if name == "rpsm":
                        for variant, values in run.std_variants.items():
                            std[variant][idx] = values
        footprint = float(np.mean(sigma * views.side / size))
        table[row] = {name: round(1000 * mpjpe(est, poses), 2) for name, est in estimates.items()}
        table[row].update(reused.get(row, {}))
        table[row]["missing_joints"] = {name: int(np.sum(~np.isfinite(est[..., 0]))) for name, est in estimates.items()}
        table[row]["footprint_image_px"] = round(footprint, 1)
        seconds[row] = {name: round(1000 * s / len(poses), 2) for name, s in spent.items()}
        if "rpsm" in estimates:
            solved = np.isfinite(estimates["rpsm"][..., 0])  # where the RPSM left a joint NaN, so is its std
            calibration[row] = {name: _std_calibration(estimates["rpsm"], np.where(solved, values, np.nan), poses)
                                for name, values in std.items()}
        print(row, {k: v for k, v in table[row].items() if k != "missing_joints"}, flush=True)
    d = detections["detector"]
    report = {
        **scene.machine(),
        "benchmark": "rpsm_accuracy_detector",
        "frames": int(len(poses)),
        "clips": {name: len(c) for name, c in clips.items()},
        "cameras": "H36M S11 calibration (4 views, H36M distortion model, ~1000 px images)",
        "detections": {
            "clean": "exact 2D", "gaussian": "Gaussian noise, std U(3, 5) image px per frame and view",
            "detector": "gaussian + 5 % of joints moved 20-80 px + left/right limbs swapped in one view in 5 % "
                        "of frames + one view missing (NaN maps) in 2 % of frames; confidences U(0.5, 1) "
                        "independent of the error (heatmap amplitude)",
            "detector_counts": {"outlier_joints": int(d.outlier.sum()), "swapped_views": int(d.swapped.sum()),
                                "missing_views": int(d.missing.sum())},
        },
        "heatmaps": f"square crops around the person (side {scene.MARGIN} x bbox, +-5 % scale, 3 % shift), "
                    "size x size, Gaussian of sigma heatmap px at the detection",
        "limb_priors": priors.source,
        "methods": {
            "triangulation": "peak-weighted DLT of the heatmap argmax (Gaussian sub-pixel), full camera model",
            "robust_triangulation": "triangulate_robust: RANSAC over view pairs, 20 px inlier threshold",
            "psm_acb2ad8, rpsm_acb2ad8": "estimate_psm of commit acb2ad8 (default RpsmConfig; psm: 0 passes)",
            "psm, rpsm": "estimate_psm of this commit (default RpsmConfig; psm: 0 passes), one LimbTracker per "
                         "clip (online limb lengths of that person, fed frame chunk by chunk)",
        },
        "mpjpe_mm": table,
        "acb2ad8_columns": f"reused from {Path(args.reuse_acb2ad8).name}" if reused else "run here",
        "ms_per_frame": seconds,
        "rpsm_std_calibration": calibration,
        "rpsm_std_ms_per_call": {name: round(1000 * s / max(1, _StdVariants.calls), 3)
                                 for name, s in _StdVariants.seconds.items()},
        "rpsm_std_ms_note": "joint_std per call (one frame: the RPSM with a LimbTracker solves frame by frame) per "
                            "variant, all in this process; curvature is the std before the a posteriori, rejected-view "
                            "and limb-ridge terms",
        "seconds": round(time.perf_counter() - STARTED, 1),
    }
    out = args.out or str(scene.RESULTS / "rpsm_accuracy_detector.json")
    Path(out).write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {out}")


STARTED = time.perf_counter()

#: The measurements behind the RPSM's defaults: this commit's RPSM with one option changed.
ABLATION_ROWS = (("gaussian", 64, 2.0), ("detector", 64, 2.0), ("detector", 256, 1.0))
ABLATIONS = {
    "default": {}, "soft_limbs_off": {"soft_limbs": False}, "width_share_0.5": {"width_share": 0.5},
    "floor_2": {"floor": 2.0}, "floor_8": {"floor": 8.0}, "blur_0.25": {"blur": 0.25}, "blur_1": {"blur": 1.0},
    "one_peak_per_map": {"peaks": 1}, "grid_always": {"skip_grid": False}, "refine_grid_2": {"refine_grid": 2},
    "passes_5": {"passes": 5}, "mean_unary_acb2ad8": {"unary": "mean"},
    "tracker_prior_floor_0.02": {"prior_floor": 0.02}, "tracker_prior_floor_0.1": {"prior_floor": 0.1},
    "tracker_rigid_std_0.004": {"rigid_std": 0.004}, "tracker_rigid_std_0.016": {"rigid_std": 0.016},
}
_TRACKER_OPTIONS = ("prior_floor", "rigid_std")


def ablation_suite(args: argparse.Namespace) -> None:
    """The RPSM of this commit with one option changed, on ``ABLATION_ROWS`` (``--suite ablation``)."""
    rig = scene.load_rig("S11")
    clips = scene.load_clips(rig, args.per_clip)
    poses = np.concatenate(list(clips.values()))
    views = scene.crops(rig, poses, seed=1)
    priors = LimbPriors.from_bone_length_file(scene.BONES_JSON)
    bounds = np.cumsum([0] + [len(c) for c in clips.values()])
    table: dict[str, dict[str, float]] = {}
    for condition, size, sigma in ABLATION_ROWS:
        row = f"{condition}_{size}px_sigma{sigma:g}"
        det, to_heatmap = scene.detections(views.uv, seed=7, **NOISE[condition]), views.at(size)
        maps = scene.render_detections(det, to_heatmap, size, sigma)
        table[row] = {}
        for name, change in ABLATIONS.items():
            config = RpsmConfig(**{k: v for k, v in change.items() if k not in _TRACKER_OPTIONS})
            limbs = {k: v for k, v in change.items() if k in _TRACKER_OPTIONS}
            est = np.full(poses.shape, np.nan)
            for first, end in zip(bounds[:-1], bounds[1:]):
                est[first:end] = estimate_psm(maps[first:end], HeatmapViews.from_rig(rig, to_heatmap[first:end]),
                                              priors, config, tracker=LimbTracker(priors, **limbs)).joints
            table[row][name] = round(1000 * mpjpe(est, poses), 2)
        print(row, table[row], flush=True)
    report = {**scene.machine(), "benchmark": "rpsm_accuracy_ablation", "frames": int(len(poses)),
              "rows": "as in rpsm_accuracy_detector.json", "variants": {k: str(v) for k, v in ABLATIONS.items()},
              "mpjpe_mm": table, "seconds": round(time.perf_counter() - STARTED, 1)}
    out = args.out or str(scene.RESULTS / "rpsm_accuracy_ablation.json")
    Path(out).write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", choices=["detector", "paper", "ablation"], default="detector",
                        help="detector: issue 15's table (default); paper: the Table 2 suite; ablation: RPSM options")
    parser.add_argument("--per-clip", type=int, default=None, help="frames per clip (default 20 / paper 60)")
    parser.add_argument("--methods", help="comma-separated subset of the detector suite's methods")
    parser.add_argument("--conditions", help="comma-separated subset of the detector suite's conditions (ROWS)")
    parser.add_argument("--out", default=None)
    parser.add_argument("--reuse-acb2ad8", help="take the acb2ad8 columns from this earlier detector-suite JSON")
    args = parser.parse_args()
    scene.require_shared()
    if args.suite == "paper":
        args.per_clip = args.per_clip or 60
        paper_suite(args)
    elif args.suite == "ablation":
        args.per_clip = args.per_clip or 20
        ablation_suite(args)
    else:
        args.per_clip = args.per_clip or 20
        detector_suite(args)


if __name__ == "__main__":
    main()
