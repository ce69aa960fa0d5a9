"""People over time: the temporal filter's jitter, accuracy and lag; tracking's identity switches.

Filter (``filter`` part). Every shared mocap clip (the shipped walking clip where ../shared is
missing; at most 30 s each, at its own rate) is projected through subject S9's four real Human3.6M
cameras (1000 x 1002 px, full distortion model), given detector-like 2D noise (Gaussian ``sigma``
px per axis, 5 % of joints missed per view, 1 % moved 30-80 px as confident outliers), and
triangulated back (DLT over the views that have the joint): the unfiltered output. Each filter
setting then runs causally over it. Per setting, averaged over clips (first 0.2 s left out):
``mpjpe_mm``; jitter as ``accel_rms_mps2`` (RMS of the second difference times rate^2, the truth's
own is given) and ``step_jitter_mm`` (RMS change of the error vector between frames); ``lag_ms``,
the delay d minimising the MPJPE of output(t) against truth(t - d) (truth interpolated, 1 ms
steps), also over the wrists alone (``lag_wrists_ms``, the fastest joints); and ``coverage`` (share
of finite output joints). ``per_joint_std`` settings get a per-joint std from the geometry (sigma *
mean depth / focal * sqrt(2 / views)) with ``measurement_noise: solver``; others use the fixed
default.

Solver (``solver`` part). The filter on the 3D stage's own output and per-joint std, as people_node
runs it: ``PeopleEstimator`` (method ``rpsm``, its filter off) on one person per frame of three
shared clips resampled to 25 Hz (at most 12 s each) through the same cameras, with two kinds of
2D noise: ``uniform`` (3 px per axis for every joint, 5 % missed, 1 % confident outliers 30-80 px)
and ``per_joint`` (per frame and view U(2, 4) px times a per-joint scale, torso 0.6 .. wrists and
ankles 2.2, times a log-normal factor per entry (sigma 0.5); 5 % missed, 3 % confident outliers
30-80 px): the weighting can only show where joints differ. Each setting then filters that output
(``fixed`` = ``measurement_std_m`` for every joint, the filter before; ``solver`` = the RPSM std
with the floor ``min_measurement_std_m``), scored as above; ``std_spearman``: rank correlation of
the RPSM std with its joint error.

Tracking (``tracking`` part). Synthetic rooms at 25 Hz (4 H36M cameras; real mocap walking in place
moved along straight paths): two walkers passing each other 0.6 m apart (pelvis to pelvis), a third
standing, a fourth entering at 4 s; person 0 hidden in every view for 1.0 s, person 1 missing from
two views for 2 s, person 2 gone for 1.5 s. Per set: detections with 3 px noise, 5 % missed
joints, 0.3 spurious people per view (shuffled), ``associate``, ``Tracker``, ``PeopleFilter``.
Confirmed tracks are matched to the true people per set by optimal assignment (mean joint
distance <= 0.5 m): ``id_switches`` (a true person's matched id changes), ``missed_person_frames``
(a true person seen in >= 2 views without a track), ``false_person_frames`` (a track matching
nobody), ``ids_created`` against the true count, ``mixed_persons`` (a person holding detections of
two true people), ``spurious_persons`` (one holding a spurious detection; the tracker's
confirmation keeps most out of the tracks), and MPJPE of the matched tracks raw and filtered.
Also the association cost per set (2 and 6 people, 4 and 8 cameras) against the exhaustive
combination search it replaced, timed in this process.

Run: ``.venv/bin/python bench/bench_people_filter.py [filter|solver|tracking]`` (a few minutes each on 2
busy cores). Writes ``bench/results/people_filter.json``; parts not run keep their previous entry.
"""

from __future__ import annotations

import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np
from _common import best_time, environment, write_result

from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.geometry.triangulation import reprojection_errors, triangulate
from mvpose_ros.core.people.association import associate
from mvpose_ros.core.people.estimator import PeopleEstimator
from mvpose_ros.core.people.filtering import FilterConfig, PeopleFilter, PoseFilter
from mvpose_ros.core.people.simulated_detections import on_path, resample_motion, turned_rig, view_detections
from mvpose_ros.core.people.tracking import Tracker, TrackerConfig, assign, pose_distances
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.io.synthetic import load_motion, resolve_rig

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "mocap"
OUT = ROOT / "bench" / "results" / "people_filter.json"
WARMUP_S = 0.2
MAX_CLIP_S = 30.0
WRISTS = [H36M17.joint_names.index("l_wrist"), H36M17.joint_names.index("r_wrist")]


def mean_us(fn, calls: int) -> float:
    """Microseconds per call of ``fn``: the best of 3 runs of ``calls`` calls (after one warm-up call)."""
    fn()
    return best_time(lambda: [fn() for _ in range(calls)]) / calls * 1e6


def clips() -> list:
    files = sorted(SHARED.glob("*.npz")) if SHARED.is_dir() else []
    return [load_motion(f) for f in files] or [load_motion("builtin")]


def noisy_triangulation(rig: CameraRig, joints: np.ndarray, sigma: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """Unfiltered (F, J, 3) output from detector-like 2D noise, and a per-joint std (F, J) from geometry."""
    uv = np.moveaxis(rig.project(joints), 0, 1)  # (F, V, J, 2)
    uv = uv + rng.normal(0.0, sigma, uv.shape)
    outlier = rng.random(uv.shape[:-1]) < 0.01
    angle = rng.uniform(0, 2 * np.pi, uv.shape[:-1])
    push = rng.uniform(30, 80, uv.shape[:-1])
    uv = uv + (outlier * push)[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    uv[rng.random(uv.shape[:-1]) < 0.05] = np.nan
    points = triangulate(uv, rig)
    depth = np.stack([cam.world_to_camera(joints)[..., 2] / cam.K[0, 0] for cam in rig], axis=1)  # (F, V, J)
    seen = np.isfinite(uv).all(axis=-1)
    views = seen.sum(axis=1)
    mean_scale = np.where(seen, depth, 0.0).sum(axis=1) / np.maximum(views, 1)
    return points, sigma * mean_scale * np.sqrt(2.0 / np.maximum(views, 2))


def run_filter(config: FilterConfig, points: np.ndarray, fps: float, std: np.ndarray | None) -> np.ndarray:
    filt = PoseFilter(points.shape[1], config, H36M17.parents)
    return np.stack([filt.update(k / fps, points[k], None if std is None else std[k])[0]
                     for k in range(len(points))])


def _shifted_truth(truth: np.ndarray, fps: float, delay_s: float) -> np.ndarray:
    t = np.arange(len(truth)) / fps
    src = np.clip((t - delay_s) * fps, 0, len(truth) - 1)
    lo = np.minimum(np.floor(src).astype(int), len(truth) - 2)
    w = (src - lo)[:, None, None]
    return (1 - w) * truth[lo] + w * truth[lo + 1]


def lag_ms(out: np.ndarray, truth: np.ndarray, fps: float, skip: int) -> float:
    """Delay (ms) minimising the MPJPE of out(t) against truth(t - d): coarse 10 ms, then 1 ms steps."""
    def err(d_ms: float) -> float:
        return float(np.nanmean(np.linalg.norm(out - _shifted_truth(truth, fps, d_ms / 1000), axis=-1)[skip:]))
    coarse = min(np.arange(-50, 301, 10), key=err)
    return float(min(np.arange(coarse - 10, coarse + 11, 1), key=err))


def filter_metrics(out: np.ndarray, truth: np.ndarray, fps: float) -> dict:
    skip = int(np.ceil(WARMUP_S * fps))
    error = out - truth
    acc = np.diff(out, 2, axis=0) * fps ** 2
    step = np.diff(error, axis=0)
    return {
        "mpjpe_mm": 1000 * float(np.nanmean(np.linalg.norm(error, axis=-1)[skip:])),
        "accel_rms_mps2": float(np.sqrt(np.nanmean(np.sum(acc ** 2, axis=-1)[skip:]))),
        "step_jitter_mm": 1000 * float(np.sqrt(np.nanmean(np.sum(step ** 2, axis=-1)[skip:]))),
        "lag_ms": lag_ms(out, truth, fps, skip),
        "lag_wrists_ms": lag_ms(out[:, WRISTS], truth[:, WRISTS], fps, skip),
        "coverage": float(np.isfinite(out[skip:]).all(axis=-1).mean()),
    }


def filter_settings() -> dict[str, tuple[FilterConfig, bool]]:
    """Named settings: (config, whether the per-joint std is given)."""
    settings = {"unfiltered": (FilterConfig(method="none"), False),
                "one_euro_mediapipe": (FilterConfig(method="one_euro", min_cutoff_hz=0.1, beta_s_per_m=40.0,
                                                    derivative_cutoff_hz=1.0), False)}
    for cutoff, beta in itertools.product((0.5, 1.0, 2.0), (2.0, 5.0, 10.0)):
        settings[f"one_euro_{cutoff:g}hz_beta{beta:g}"] = (
            FilterConfig(method="one_euro", min_cutoff_hz=cutoff, beta_s_per_m=beta), False)
    for noise in (1.0, 2.0, 3.0, 5.0, 8.0):
        settings[f"kalman_a{noise:g}"] = (FilterConfig(method="kalman", acceleration_noise=noise), False)
    for noise in (0.5, 1.0, 2.0):
        settings[f"kalman_a{noise:g}_per_joint_std"] = (
            FilterConfig(method="kalman", acceleration_noise=noise, measurement_noise="solver", std_scale=1.0), True)
    for gate in (0.0, 3.0, 6.0):
        settings[f"kalman_default_gate{gate:g}"] = (FilterConfig(gate_sigma=gate), False)
    settings["kalman_default"] = (FilterConfig(), False)
    settings["kalman_default_per_joint_std"] = (FilterConfig(measurement_noise="solver", std_scale=1.0), True)
    settings["kalman_default_bones"] = (FilterConfig(bone_lengths=True), False)
    settings["kalman_default_bones_per_joint_std"] = (
        FilterConfig(bone_lengths=True, measurement_noise="solver", std_scale=1.0), True)
    return settings


def summarize(rows: dict[str, list[dict]]) -> dict:
    """Per setting, the mean over clips of each metric, and its ratios to / lag over ``unfiltered``."""
    summary = {name: {key: float(np.mean([r[key] for r in rs])) for key in rs[0]} for name, rs in rows.items()}
    base = summary["unfiltered"]
    for values in summary.values():
        values["accel_ratio"] = values["accel_rms_mps2"] / base["accel_rms_mps2"]
        values["mpjpe_ratio"] = values["mpjpe_mm"] / base["mpjpe_mm"]
        values["added_lag_ms"] = values["lag_ms"] - base["lag_ms"]
    return summary


def filter_part(rng) -> dict:
    rig = resolve_rig("h36m:S9")
    settings = filter_settings()
    result: dict = {"clips": [], "sigma_px": {}}
    for sigma in (3.0, 5.0):
        rows: dict[str, list[dict]] = {name: [] for name in settings}
        for motion in clips():
            truth = motion.joints[: int(MAX_CLIP_S * motion.fps)]
            points, std = noisy_triangulation(rig, truth, sigma, rng)
            if sigma == 3.0:
                result["clips"].append({"name": motion.name, "fps": motion.fps, "frames": len(truth)})
            for name, (config, with_std) in settings.items():
                rows[name].append(filter_metrics(run_filter(config, points, motion.fps, std if with_std else None),
                                                 truth, motion.fps))
        result["sigma_px"][f"{sigma:g}"] = {"settings": summarize(rows), "per_clip": rows}
    result["truth_accel_rms_mps2"] = float(np.mean([
        np.sqrt(np.nanmean(np.sum((np.diff(m.joints[: int(MAX_CLIP_S * m.fps)], 2, axis=0) * m.fps ** 2) ** 2, -1)))
        for m in clips()]))
    pose = clips()[0].joints[0]
    result["update_us"] = {}
    for method in ("one_euro", "kalman"):
        filt, clock = PoseFilter(17, FilterConfig(method=method)), iter(np.arange(0, 1e6, 0.04))
        result["update_us"][method] = mean_us(lambda f=filt, c=clock: f.update(next(c), pose), 2000)
    return result


SOLVER_CLIPS = ("h36m_S11_walking_1", "bandai_dataset-1_kick_normal_001", "cmu_131_01")
SOLVER_RATE_HZ, SOLVER_MAX_S = 25.0, 12.0
#: per-joint 2D noise scale of the ``per_joint`` rows (H36M17 order): torso 0.6 .. wrists / ankles 2.2
JOINT_SCALE = np.array([0.6, 0.8, 1.5, 2.2, 0.8, 1.5, 2.2, 0.6, 0.6, 1.0, 1.2, 1.0, 1.5, 2.2, 1.0, 1.5, 2.2])


def noisy_views(rig: CameraRig, truth: np.ndarray, kind: str, rng) -> tuple[np.ndarray, np.ndarray]:
    """(F, V, J, 2) detections (NaN missed) and (F, V, J) confidences (1, blind to the error) of one person."""
    uv = np.moveaxis(rig.project(truth), 0, 1)
    if kind == "uniform":
        sigma, outliers = np.full(uv.shape[:-1], 3.0), 0.01
    else:
        sigma = (rng.uniform(2, 4, uv.shape[:2])[..., None] * JOINT_SCALE
                 * rng.lognormal(0.0, 0.5, uv.shape[:-1]))
        outliers = 0.03
    uv = uv + sigma[..., None] * rng.normal(0.0, 1.0, uv.shape)
    angle = rng.uniform(0, 2 * np.pi, uv.shape[:-1])
    push = np.where(rng.random(uv.shape[:-1]) < outliers, rng.uniform(30, 80, uv.shape[:-1]), 0.0)
    uv = uv + push[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    uv[rng.random(uv.shape[:-1]) < 0.05] = np.nan
    return uv, np.where(np.isfinite(uv).all(axis=-1), 1.0, 0.0)


def solver_output(rig: CameraRig, truth: np.ndarray, kind: str, rng, priors) -> tuple[np.ndarray, np.ndarray]:
    """(F, J, 3) RPSM joints and (F, J) RPSM std of ``PeopleEstimator`` (filter off; NaN where nobody)."""
    uv, conf = noisy_views(rig, truth, kind, rng)
    estimator = PeopleEstimator("rpsm", people_filter=FilterConfig(method="none", measurement_noise="solver"),
                                priors=priors)
    joints, std = np.full(truth.shape, np.nan), np.full(truth.shape[:2], np.nan)
    for f in range(len(truth)):
        found = estimator(f / SOLVER_RATE_HZ, [uv[f, v][None] for v in range(len(rig))],
                          [conf[f, v][None] for v in range(len(rig))], rig)
        if len(found.ids):
            joints[f], std[f] = found.joints[0], found.std[0]
    return joints, std


def solver_settings() -> dict[str, FilterConfig]:
    fixed, solver = {"measurement_noise": "fixed"}, {"measurement_noise": "solver", "std_scale": 1.0}
    kalman = {"kalman_fixed": FilterConfig(**fixed),  # the filter before the solver's std was fed in
              "kalman_default": FilterConfig()}  # the shipped default
    for floor in (0.002, 0.005, 0.01):
        kalman[f"kalman_solver_floor{floor * 1000:g}mm"] = FilterConfig(**solver, min_measurement_std_m=floor)
    for scale in (0.5, 1.5, 2.0, 3.0):
        kalman[f"kalman_solver_scale{scale:g}"] = FilterConfig(measurement_noise="solver", std_scale=scale)
    for level in (0.01, 0.03, 0.04):  # the same filter at other fixed levels: the level apart from the ranking
        kalman[f"kalman_fixed_{level * 1000:g}mm"] = FilterConfig(**fixed, measurement_std_m=level)
    kalman["kalman_bones_solver_scale2"] = FilterConfig(bone_lengths=True, measurement_noise="solver", std_scale=2.0)
    kalman["kalman_bones"] = FilterConfig(**fixed, bone_lengths=True)
    kalman["kalman_bones_solver"] = FilterConfig(**solver, bone_lengths=True)
    euro = dict(method="one_euro", min_cutoff_hz=0.1, beta_s_per_m=40.0, derivative_cutoff_hz=1.0)
    return {"unfiltered": FilterConfig(method="none"), **kalman,
            "one_euro_mediapipe": FilterConfig(**euro, **fixed),
            "one_euro_mediapipe_solver": FilterConfig(**euro, **solver),
            "one_euro_1hz_beta10": FilterConfig(method="one_euro", min_cutoff_hz=1.0, beta_s_per_m=10.0, **fixed),
            "one_euro_1hz_beta10_solver": FilterConfig(method="one_euro", min_cutoff_hz=1.0, beta_s_per_m=10.0,
                                                       **solver),
            "one_euro_1hz_beta10_solver_scale2": FilterConfig(method="one_euro", min_cutoff_hz=1.0, beta_s_per_m=10.0,
                                                              measurement_noise="solver", std_scale=2.0)}


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    ra, rb = np.argsort(np.argsort(a[ok])), np.argsort(np.argsort(b[ok]))
    return float(np.corrcoef(ra, rb)[0, 1])


def solver_part(rng) -> dict:
    rig = resolve_rig("h36m:S9")
    priors = LimbPriors.default()
    motions = {m.name: m for m in clips()}
    chosen = [motions[n] for n in SOLVER_CLIPS if n in motions] or list(motions.values())[:1]
    settings = solver_settings()
    result: dict = {"rate_hz": SOLVER_RATE_HZ, "clips": [m.name for m in chosen], "noise": {}}
    for kind in ("uniform", "per_joint"):
        rows: dict[str, list[dict]] = {name: [] for name in settings}
        spearman, stds, rpsm_s = [], [], 0.0
        for motion in chosen:
            truth = resample_motion(motion.joints, motion.fps, SOLVER_RATE_HZ,
                                    min(SOLVER_MAX_S, len(motion.joints) / motion.fps))
            start = time.perf_counter()
            points, std = solver_output(rig, truth, kind, rng, priors)
            rpsm_s += time.perf_counter() - start
            stds.append(std.ravel())
            spearman.append(_spearman(std.ravel(), np.linalg.norm(points - truth, axis=-1).ravel()))
            for name, config in settings.items():
                rows[name].append(filter_metrics(run_filter(config, points, SOLVER_RATE_HZ, std), truth,
                                                 SOLVER_RATE_HZ))
        result["noise"][kind] = {"settings": summarize(rows), "per_clip": rows, "std_spearman": spearman,
                                 "std_median_m": float(np.nanmedian(np.concatenate(stds))), "rpsm_wall_s": rpsm_s}
    return result


def crossing_scene(rate: float, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, 4, J, 3) people and (F, 4, V) hidden masks of the tracking scene (see the module docstring)."""
    motions = {m.name: m for m in clips()}
    walk = motions.get("h36m_S11_walking_1") or next(iter(motions.values()))
    other_walk = motions.get("cmu_131_01", walk)
    stand = motions.get("h36m_S1_posing_1", walk)
    wave = motions.get("bandai_dataset-2_wave-right-hand_normal_001", walk)
    a = on_path(resample_motion(walk.joints, walk.fps, rate, duration), (-1.4, 0.1), (1.6, 0.1))
    b = on_path(resample_motion(other_walk.joints, other_walk.fps, rate, duration), (1.6, 0.7), (-1.4, 0.7))
    c = on_path(resample_motion(stand.joints, stand.fps, rate, duration), (0.1, 2.2), (0.3, 2.0))
    d = on_path(resample_motion(wave.joints, wave.fps, rate, duration), (0.2, -1.4), (0.4, -1.2))
    people = np.stack([a, b, c, d], axis=1)
    t = np.arange(len(people)) / rate
    hidden = np.zeros((len(people), 4, 4), dtype=bool)
    hidden[(t >= 1.0) & (t < 2.0), 0, :] = True  # person 0: 1 s unseen
    hidden[(t >= 2.5) & (t < 4.5), 1, :2] = True  # person 1: out of two views for 2 s
    hidden[(t >= 5.0) & (t < 6.5), 2, :] = True  # person 2: gone 1.5 s
    hidden[t < 4.0, 3, :] = True  # person 3 enters at 4 s
    return people, hidden


def match_tracks(truth: np.ndarray, visible: np.ndarray, poses: np.ndarray, gate: float = 0.5) -> dict[int, int]:
    """True person -> index of the pose matched by optimal assignment (mean joint distance <= gate)."""
    P, T = len(truth), len(poses)
    if not P or not T:
        return {}
    dist = pose_distances(truth, poses)
    allowed = (dist <= gate) & visible[:, None]
    cost = np.full((P + T, T + P), 1e6)
    cost[:P, :T] = np.where(allowed, dist, 1e6)
    cost[np.arange(P), T + np.arange(P)] = gate
    cost[P + np.arange(T), np.arange(T)] = gate
    cost[P:, T:] = 0
    col = assign(cost)[:P]
    return {p: int(col[p]) for p in range(P) if col[p] < T and allowed[p, col[p]]}


def tracking_run(rig: CameraRig, people: np.ndarray, hidden: np.ndarray, rate: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    tracker = Tracker(TrackerConfig())
    smoother = PeopleFilter(people.shape[2], FilterConfig(), H36M17.parents)
    last_id: dict[int, int] = {}
    counts = {"id_switches": 0, "missed_person_frames": 0, "false_person_frames": 0, "person_frames": 0,
              "mixed_persons": 0, "spurious_persons": 0, "persons": 0}
    raw_err, filt_err, ids_seen = [], [], set()
    for f in range(len(people)):
        stamp = f / rate
        dets = view_detections(rig, people[f], rng, noise_px=3.0, missed_joint=0.05, hidden=hidden[f],
                               spurious=0.3)
        persons = associate(dets.points, dets.confidences, rig)
        for person in persons:
            who = {int(dets.truth[v][i]) for v, i in enumerate(person.views) if i >= 0}
            counts["mixed_persons"] += len(who - {-1}) > 1
            counts["spurious_persons"] += -1 in who
        counts["persons"] += len(persons)
        poses = np.stack([p.joints for p in persons]) if persons else np.zeros((0, people.shape[2], 3))
        ids = tracker.update(stamp, poses)
        filtered, _ = smoother.update(stamp, ids, poses)
        confirmed = np.flatnonzero(ids >= 0)
        visible = np.array([sum(p in set(t.tolist()) for t in dets.truth) >= 2 for p in range(people.shape[1])])
        matched = match_tracks(people[f], visible, poses[confirmed])
        counts["person_frames"] += int(visible.sum())
        counts["missed_person_frames"] += int(visible.sum()) - len(matched)
        counts["false_person_frames"] += len(confirmed) - len(matched)
        for p, k in matched.items():
            track = int(ids[confirmed[k]])
            ids_seen.add(track)
            counts["id_switches"] += p in last_id and last_id[p] != track
            last_id[p] = track
            raw_err.append(np.nanmean(np.linalg.norm(poses[confirmed[k]] - people[f, p], axis=-1)))
            filt_err.append(np.nanmean(np.linalg.norm(filtered[confirmed[k]] - people[f, p], axis=-1)))
    counts["ids_created"] = len(ids_seen)
    counts["true_people"] = int(people.shape[1])
    counts["mpjpe_raw_mm"] = 1000 * float(np.mean(raw_err))
    counts["mpjpe_filtered_mm"] = 1000 * float(np.mean(filt_err))
    return counts


def exhaustive_associate(detections, confidences, rig, threshold_px=25.0, min_views=2, min_confidence=0.3):
    """The association this module replaced (scores all (P + 1) ** V choices): the timing baseline."""
    V, J = len(rig), detections[0].shape[1]
    counts = [len(d) for d in detections]
    combos = np.array(list(itertools.product(*[range(-1, c) for c in counts])), dtype=int).reshape(-1, V)
    combos = combos[(combos >= 0).sum(axis=1) >= min_views]
    pts = np.full((len(combos), V, J, 2), np.nan)
    wts = np.zeros((len(combos), V, J))
    for v in range(V):
        chosen = combos[:, v] >= 0
        pts[chosen, v] = detections[v][combos[chosen, v]]
        wts[chosen, v] = confidences[v][combos[chosen, v]]
    usable = (wts >= min_confidence) & np.isfinite(pts).all(axis=-1)
    pts = np.where(usable[..., None], pts, np.nan)
    joints = triangulate(pts, rig, np.where(usable, wts, 0.0))
    err = np.where(usable, reprojection_errors(joints, pts, rig), np.nan)
    with np.errstate(all="ignore"):
        per_view = np.nanmedian(np.where(usable.any(axis=-1, keepdims=True), err, np.inf), axis=-1)
    chosen = combos >= 0
    per_view = np.where(chosen, per_view, 0.0)
    consistent = np.all(per_view < threshold_px, axis=1)
    nviews = chosen.sum(axis=1)
    order = np.lexsort((np.where(consistent, per_view.sum(axis=1) / np.maximum(nviews, 1), np.inf), -nviews))
    taken, persons = [set() for _ in range(V)], []
    for c in order:
        if consistent[c] and not any(combos[c, v] in taken[v] for v in range(V) if combos[c, v] >= 0):
            for v in range(V):
                if combos[c, v] >= 0:
                    taken[v].add(int(combos[c, v]))
            persons.append(c)
    return persons


def association_cost(rng) -> dict:
    rig4 = resolve_rig("h36m:S9")
    rig8 = CameraRig(tuple(rig4) + tuple(turned_rig(rig4, np.pi / 4, (0.1, 0.4))))
    motion = clips()[0]
    pose = motion.joints[0] - motion.joints[0, :1] * np.array([1, 1, 0])
    out = {}
    for people_count, rig in ((2, rig4), (4, rig4), (6, rig4), (6, rig8)):
        angles = np.arange(people_count) / people_count * 2 * np.pi
        people = np.stack([pose + np.array([0.1 + 1.6 * np.cos(a), 0.4 + 1.6 * np.sin(a), 0.0]) for a in angles])
        dets = view_detections(rig, people, rng, noise_px=3.0, missed_joint=0.05)
        combos = int(np.prod([len(d) + 1 for d in dets.points]))
        row = {"people": people_count, "cameras": len(rig), "exhaustive_combinations": combos,
               "pairwise_ms": mean_us(lambda d=dets, r=rig: associate(d.points, d.confidences, r), 20) / 1000}
        if combos <= 5000:
            row["exhaustive_ms"] = mean_us(lambda d=dets, r=rig: exhaustive_associate(d.points, d.confidences, r),
                                           5) / 1000
            row["speedup"] = row["exhaustive_ms"] / row["pairwise_ms"]
        out[f"{people_count}p_{len(rig)}cam"] = row
    return out


def tracking_part(rng) -> dict:
    rate, duration = 25.0, 8.0
    rig = resolve_rig("h36m:S9")
    people, hidden = crossing_scene(rate, duration)
    runs = [tracking_run(rig, people, hidden, rate, seed) for seed in range(5)]
    total = {key: float(np.sum([r[key] for r in runs])) for key in runs[0] if not key.startswith("mpjpe")}
    for key in ("mpjpe_raw_mm", "mpjpe_filtered_mm"):
        total[key] = float(np.mean([r[key] for r in runs]))
    closest = float(np.nanmin(np.linalg.norm(people[:, 0, 0, :2] - people[:, 1, 0, :2], axis=-1)))
    return {"rate_hz": rate, "duration_s": duration, "seeds": 5, "closest_pelvis_distance_m": closest,
            "runs": runs, "total": total, "association_cost": association_cost(rng)}


def main(argv: list[str]) -> None:
    parts = argv[1:] or ["filter", "solver", "tracking"]
    rng = np.random.default_rng(0)
    previous = json.loads(OUT.read_text()) if OUT.exists() else {}
    payload = {"shared_data": SHARED.is_dir()}
    start = time.perf_counter()
    payload["filter"] = filter_part(rng) if "filter" in parts else previous.get("filter")
    payload["solver"] = solver_part(rng) if "solver" in parts else previous.get("solver")
    payload["tracking"] = tracking_part(rng) if "tracking" in parts else previous.get("tracking")
    payload["wall_s"] = time.perf_counter() - start
    write_result(OUT, payload)
    print(json.dumps({k: v for k, v in environment().items() if k in ("date", "machine")}))
    if payload["filter"]:
        for sigma, block in payload["filter"]["sigma_px"].items():
            for name, row in block["settings"].items():
                print(f"{sigma} px {name:34s} mpjpe {row['mpjpe_mm']:6.1f} mm  accel x{row['accel_ratio']:.2f}  "
                      f"jitter {row['step_jitter_mm']:5.1f} mm  lag {row['lag_ms']:3.0f} ms  "
                      f"wrists {row['lag_wrists_ms']:3.0f} ms  cov {row['coverage']:.3f}")
    for kind, block in (payload["solver"] or {}).get("noise", {}).items():
        print(f"solver {kind}: std Spearman {np.round(block['std_spearman'], 3).tolist()}")
        for name, row in block["settings"].items():
            print(f"{kind:9s} {name:30s} mpjpe {row['mpjpe_mm']:6.1f} mm  accel x{row['accel_ratio']:.2f}  "
                  f"jitter {row['step_jitter_mm']:5.1f} mm  lag {row['lag_ms']:3.0f} ms  "
                  f"wrists {row['lag_wrists_ms']:3.0f} ms  cov {row['coverage']:.3f}")
    if payload["tracking"]:
        print(json.dumps(payload["tracking"]["total"], indent=1))
        print(json.dumps(payload["tracking"]["association_cost"], indent=1))


if __name__ == "__main__":
    main(sys.argv)
