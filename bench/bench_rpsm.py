"""Speed of the fast exact PSM / RPSM against the dense reference, and of `mvpose lift` end to end.

Scene (``rpsm_scene``): real H36M S11 walking frames through the real H36M S11 calibration, 4 views,
17 joints, 64x64 crop heatmaps (5 px jitter). Cases (medians over frames, wall clock; CPU time beside):

- ``psm16_rpsm10``: PSM on 16^3 bins + 10 RPSM passes (3x3x3), one frame per call (latency) and 32
  frames per call (throughput, per frame);
- ``psm32``: PSM on 32^3 bins, no passes, one frame per call;
- ``dense16_rpsm10``: the same as ``psm16_rpsm10`` with the dense reference solver
  (``pictorial_dense.max_product_dense_grid``: M x M tables per limb) on a few frames: the ratio baseline;
- kernels alone (t = 0 max-product, ``max_product_grid`` vs dense) at 8^3, 12^3 and 16^3; the dense
  kernel's 32^3 time is extrapolated from those as ~N^6 (its tables would need 1 GiB per limb), and so is
  ``psm32``'s ratio;
- ``lift``: `mvpose lift` on 1,000 frames (keypoints with 2 px noise, K/R/t/dist cameras with the
  OpenCV-order H36M distortion) in a subprocess, per method; its ratio baseline is the dense pipeline's
  per-frame time (estimated: a dense lift of 1,000 frames would take hours).

- ``vs_acb2ad8``: the whole estimate (4 views, 17 joints, 64x64 maps, one frame per call, as rpsm_node
  calls it) of this commit against commit acb2ad8's (``legacy_rpsm``: that commit's package loaded beside
  this one), against ``SPEED_BASE`` (the commit before the issue-15 speed work on the kernels) and
  ``COMPILE_BASE`` (the commit before the kernels were rewritten for compile time), alternated frame by frame
  in this process; median wall and CPU ms, and their ratios; this commit also with
  ``RpsmConfig(compiled=False)`` (the numpy reference path) and with only ``FIRST_GROUPS`` usable (what
  estimates take while the other groups still compile);
- ``numba``: the background compile of the kernels an RPSM estimate uses (``compiled.PRODUCT``) in fresh
  processes with an empty cache each (``--compile-repeats``, medians; per group in the order compiled, a later
  group reusing the callees of the earlier ones; until ``FIRST_GROUPS`` serve), the cache load in a fresh
  process, ``COMPILE_BASE``'s kernels the same way, each group alone in a fresh process with an empty cache
  (numba's import and first-compile set-up included), and ``SPEED_BASE``'s kernels, per kernel in the order
  its ``_warm`` compiled them.

The machine is shared with other jobs: the load average (and ``uptime``) is recorded at the start and the
end, and wall times carry that noise (CPU times less so). Run:
``.venv/bin/python bench/bench_rpsm.py [--only-ratio]``. Writes ``bench/results/rpsm_speed.json``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rpsm_scene as scene  # noqa: E402

from mvpose_ros.core.heatmaps.views import HeatmapViews  # noqa: E402
from mvpose_ros.core.pose3d.dense_reference import max_product_dense_grid  # noqa: E402
from mvpose_ros.core.pose3d.limb_priors import LimbPriors  # noqa: E402
from mvpose_ros.core.pose3d.max_product import max_product_grid  # noqa: E402
from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm  # noqa: E402
from mvpose_ros.core.skeleton import H36M17  # noqa: E402


def per_frame(run, frames: list[np.ndarray]) -> dict:
    """Median wall and CPU ms per frame of ``run(frame_indices)`` over the given index batches."""
    wall, cpu = [], []
    for idx in frames:
        w, c = time.perf_counter(), time.process_time()
        run(idx)
        wall.append((time.perf_counter() - w) / len(idx))
        cpu.append((time.process_time() - c) / len(idx))
    return {"ms_per_frame": round(1000 * float(np.median(wall)), 3),
            "cpu_ms_per_frame": round(1000 * float(np.median(cpu)), 3),
            "calls": len(frames), "frames_per_call": len(frames[0])}


def lift_case(poses: np.ndarray, method: str, workdir: Path) -> dict:
    from mvpose_ros.core.calibration import load_rig

    rig = load_rig(scene.H36M_JSON, subject="S11", distortion="plumb_bob")
    rng = np.random.default_rng(0)
    keypoints = np.moveaxis(rig.project(poses), 0, 1) + rng.normal(scale=2.0, size=(len(poses), len(rig), 17, 2))
    cams = list(rig)
    path = workdir / "lift_in.npz"
    np.savez(path, keypoints_2d=keypoints, K=np.stack([c.K for c in cams]), R=np.stack([c.R for c in cams]),
             t=np.stack([c.t for c in cams]), dist=np.stack([c.dist for c in cams]),
             image_sizes=np.array([[c.width, c.height] for c in cams]), keypoints_3d_gt=poses)
    start, children = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "lift", str(path), "--method", method,
                           "--out", str(workdir / "lift_out.npz"), "--json"], capture_output=True, text=True,
                          check=True, cwd=scene.ROOT)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (children.ru_utime + children.ru_stime)
    report = json.loads(done.stdout)
    return {"frames": report["frames"], "frames_per_second": report["frames_per_second"],
            "seconds_in_command": report["seconds"], "process_wall_seconds": round(wall, 3),
            "frames_per_second_with_process_start": round(report["frames"] / wall, 2),
            "process_cpu_seconds": round(cpu, 3), "frames_per_cpu_second": round(report["frames"] / cpu, 2),
            "mpjpe_mm": report.get("mpjpe_mm")}


#: The commit before the issue-15 work on the kernels' speed and compile time (its kernels are the baseline).
SPEED_BASE = "8d9142d"
_BASE_NAME = "mvpose_speed_base"
#: The commit before the kernels were rewritten for compile time (its kernels: the 17:54 rpsm_speed.json's).
COMPILE_BASE = "6a50cc8"
_COMPILE_BASE_NAME = "mvpose_compile_base"
#: The groups that serve first (``compiled.PRODUCT``'s order): the per-frame time while the others compile.
FIRST_GROUPS = ("refine_passes", "project_rig")


def versus_acb2ad8(rig, maps, views, priors, frames: int) -> dict:
    """Single-frame estimates of this commit (also on the numpy path and with only ``FIRST_GROUPS``), of acb2ad8,
    ``SPEED_BASE`` and ``COMPILE_BASE``, alternated; medians and ratios.
    """
    import legacy_rpsm

    from mvpose_ros.core.pose3d import compiled
    from mvpose_ros.core.pose3d.limb_online import LimbTracker

    compiled.wait()
    old, old_views = legacy_rpsm.pictorial(), legacy_rpsm.views()
    bases = {}
    for commit, name in ((SPEED_BASE, _BASE_NAME), (COMPILE_BASE, _COMPILE_BASE_NAME)):
        package = legacy_rpsm.load(commit, name=name).__name__
        modules = [importlib.import_module(f"{package}.core.{m}") for m in ("pose3d.pictorial", "heatmaps.views",
                                                                             "pose3d.limb_online")]
        importlib.import_module(f"{package}.core.pose3d.compiled").wait()
        bases[commit] = (modules[0], modules[1], modules[2].LimbTracker(priors))
    tracker, first_tracker, numpy_tracker = LimbTracker(priors), LimbTracker(priors), LimbTracker(priors)

    def first_groups_only(i: int):
        with compiled.only(*FIRST_GROUPS):
            return estimate_psm(maps[i], HeatmapViews.from_rig(rig, views.to_heatmap[i]), priors,
                                RpsmConfig(batch_size=1), tracker=first_tracker)

    def base_run(commit: str):
        pictorial, base_views, base_tracker = bases[commit]
        return lambda i: pictorial.estimate_psm(maps[i], base_views.HeatmapViews.from_rig(rig, views.to_heatmap[i]),
                                                priors, pictorial.RpsmConfig(batch_size=1), tracker=base_tracker)

    runs = {
        "this_commit": lambda i: estimate_psm(maps[i], HeatmapViews.from_rig(rig, views.to_heatmap[i]), priors,
                                              RpsmConfig(batch_size=1), tracker=tracker),
        "this_commit_first_groups_only": first_groups_only,
        "this_commit_numpy_path": lambda i: estimate_psm(maps[i], HeatmapViews.from_rig(rig, views.to_heatmap[i]),
                                                         priors, RpsmConfig(batch_size=1, compiled=False),
                                                         tracker=numpy_tracker),
        "acb2ad8": lambda i: old.estimate_psm(maps[i], old_views.HeatmapViews.from_rig(rig, views.to_heatmap[i]),
                                              priors, old.RpsmConfig(batch_size=1)),
        SPEED_BASE: base_run(SPEED_BASE),
        COMPILE_BASE: base_run(COMPILE_BASE),
    }
    for run in runs.values():
        run(0)  # warm-up
    wall = {name: [] for name in runs}
    cpu = {name: [] for name in runs}
    results = {name: [] for name in runs}
    for i in range(frames):
        for name, run in runs.items():
            w, c = time.perf_counter(), time.process_time()
            result = run(i)
            wall[name].append(time.perf_counter() - w)
            cpu[name].append(time.process_time() - c)
            results[name].append(result.joints)
    out = {name: {"ms_per_frame": round(1000 * float(np.median(wall[name])), 3),
                  "cpu_ms_per_frame": round(1000 * float(np.median(cpu[name])), 3)} for name in runs}
    for name in ("this_commit", "this_commit_first_groups_only", "this_commit_numpy_path"):
        for other in ("acb2ad8", SPEED_BASE, COMPILE_BASE, "this_commit_numpy_path"):
            if other == name:
                continue
            out[name][f"ratio_{other}_over_this"] = round(out[other]["ms_per_frame"] / out[name]["ms_per_frame"], 2)
            out[name][f"cpu_ratio_{other}_over_this"] = round(
                out[other]["cpu_ms_per_frame"] / out[name]["cpu_ms_per_frame"], 2)
    for other in (SPEED_BASE, COMPILE_BASE, "this_commit_first_groups_only", "this_commit_numpy_path"):
        same = [np.nanmax(np.abs(a - b)) for a, b in zip(results["this_commit"], results[other])]
        out[f"max_joint_difference_to_{other}_m"] = float(np.max(same))
    out["first_groups"] = list(FIRST_GROUPS)
    out["frames"] = frames
    out["target_ms"] = 5.0
    return out


_GROUPS_CODE = """
import importlib, json, sys, time
if sys.argv[1] == "-":
    from mvpose_ros.core.pose3d import compiled
else:  # a commit's package beside this one (legacy_rpsm)
    sys.path.insert(0, sys.argv[1])
    import legacy_rpsm
    compiled = importlib.import_module(legacy_rpsm.load(sys.argv[2], name=sys.argv[3]).__name__
                                       + ".core.pose3d.compiled")
start, cpu = time.perf_counter(), time.process_time()
names = tuple(sys.argv[4:]) or compiled.PRODUCT
first = [n for n in names if n in FIRST] if names == compiled.PRODUCT and names[:2] == FIRST else []
ok = compiled.wait(600, tuple(first)) if first else True
first_wall, first_cpu = time.perf_counter() - start, time.process_time() - cpu
ok = compiled.wait(600, names) and ok
print(json.dumps({"ok": ok, "wall": time.perf_counter() - start, "cpu": time.process_time() - cpu,
                  "first_wall": first_wall if first else None, "first_cpu": first_cpu if first else None,
                  "import": compiled.import_seconds, "groups": compiled.group_seconds,
                  "import_cpu": getattr(compiled, "import_cpu_seconds", None),
                  "groups_cpu": getattr(compiled, "group_cpu_seconds", None)}))
""".replace("FIRST", repr(FIRST_GROUPS))

# SPEED_BASE's compiled module compiled everything in one ``_warm``; the same calls, each timed.
_BASE_CODE = """
import importlib, json, sys, time
sys.path.insert(0, sys.argv[1])
import legacy_rpsm
import numpy as np
name = legacy_rpsm.load(sys.argv[2], name=sys.argv[3]).__name__
c = importlib.import_module(name + ".core.pose3d.compiled")
start, cpu = time.perf_counter(), time.process_time()
c._compile_all()
times = {"import": time.perf_counter() - start}
i8 = np.int64
rig = (np.eye(3)[None], np.array([[0.0, 0.0, 5.0]]), np.array([[500.0, 0.0, 10.0, 500.0, 10.0]]),
       np.zeros(1, i8), np.zeros((1, 5)), np.ones(1), np.ones(1, bool))
points = np.zeros((1, 1, 3))
peaks = [np.zeros((1, 1, 1, 1)) for _ in range(4)]
tree = (np.zeros(0, i8), np.zeros(0, i8), np.zeros(0), np.zeros(0), np.zeros(0))
class Unary:
    pu, pv, relative, base_var = peaks
    weight, floor = np.ones((1, 1, 1)), 4.5
class Tree:
    parents, children, lo2, hi2, length = tree
steps = {
    "project_rig": lambda: [c.project_rig(rig, points, a) for a in (None, np.zeros((1, 1, 2, 3)))],
    "peak_log_score": lambda: c.peak_log_score(*peaks, np.ones((1, 1, 1)), np.zeros((1, 1, 1, 1, 2)), 4.5),
    "refine_dp": lambda: [c.refine_dp(np.zeros((1, 1, 1, 3)), np.zeros((1, 1, 1)), *tree, s, 0)
                          for s in (None, np.zeros(0))],
    "find_peaks": lambda: c.find_peaks(np.zeros((1, 1, 1, 3, 3), np.float32), 2, 0.3, 0.4),
    "robust_points": lambda: c.robust_points(np.zeros((1, 2, 1, 2)), np.zeros((1, 2, 3, 4)), np.zeros((1, 2, 1)),
                                             np.zeros((1, 2, 1, 2)), 1.0, rig, None),
    "refine_passes": lambda: [c.refine_passes(points, None, False, np.zeros((1, 3)), np.ones(1), np.zeros((1, 1, 1)),
                                              Unary, rig, a, Tree, s, 0, np.zeros(1))
                              for s in (None, np.zeros(0)) for a in (None, np.zeros((1, 1, 2, 3)))],
}
for key, step in steps.items():
    begin = time.perf_counter()
    step()
    times[key] = time.perf_counter() - begin
print(json.dumps({"wall": time.perf_counter() - start, "cpu": time.process_time() - cpu, "kernels": times}))
"""


def _fresh(code: str, *args: str, cache: str) -> dict:
    """Run ``code`` in a fresh interpreter with numba's cache in ``cache``; its JSON line."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=True,
                          cwd=scene.ROOT, env=env)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _rounded(values: dict) -> dict:
    return {k: round(v, 3) for k, v in values.items()}


def _median(runs: list[dict], key: str) -> float:
    return round(float(np.median([r[key] for r in runs])), 3)


def _cold(args: tuple[str, ...], repeats: int) -> dict:
    """``repeats`` cold compiles (fresh process, empty cache each) of ``_GROUPS_CODE`` and one cache load."""
    runs = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as cache:
            runs.append(_fresh(_GROUPS_CODE, *args, cache=cache))
            if len(runs) == 1:
                cached = _fresh(_GROUPS_CODE, *args, cache=cache)
    out = {"cold_compile_seconds": _median(runs, "wall"), "cold_compile_cpu_seconds": _median(runs, "cpu"),
           "cold_compile_seconds_each": [round(r["wall"], 3) for r in runs],
           "cold_compile_cpu_seconds_each": [round(r["cpu"], 3) for r in runs],
           "numba_import_seconds": _median(runs, "import"),
           "groups_seconds_in_order": {g: round(float(np.median([r["groups"][g] for r in runs])), 3)
                                       for g in runs[0]["groups"]},
           "cached_load_seconds": round(cached["wall"], 3)}
    if runs[0]["groups_cpu"] is not None:  # the compiling thread's CPU (this commit; older ones lack it)
        out["numba_import_cpu_seconds"] = _median(runs, "import_cpu")
        out["groups_cpu_seconds_in_order"] = {g: round(float(np.median([r["groups_cpu"][g] for r in runs])), 3)
                                              for g in runs[0]["groups_cpu"]}
    if runs[0]["first_wall"] is not None:
        out["first_groups_seconds"] = _median(runs, "first_wall")
        out["first_groups_cpu_seconds"] = _median(runs, "first_cpu")
    return out


def numba_warm_times(repeats: int) -> dict:
    """Cold compile (empty cache) and cache load of the kernels in fresh processes: now, at ``COMPILE_BASE``
    (same code path) and at ``SPEED_BASE``; each group alone now.
    """
    bench_dir = str(Path(__file__).resolve().parent)
    this = _cold(("-", "-", "-"), repeats)
    compile_base = _cold((bench_dir, COMPILE_BASE, _COMPILE_BASE_NAME), repeats)
    alone = {}
    for group in ("refine_passes", "project_rig", "find_peaks", "peak_log_score", "robust_points", "refine_dp"):
        with tempfile.TemporaryDirectory() as cache:
            run = _fresh(_GROUPS_CODE, "-", "-", "-", group, cache=cache)
        alone[group] = {"seconds": round(run["wall"], 3), "cpu_seconds": round(run["cpu"], 3),
                        "numba_import_seconds": round(run["import"], 3)}
    with tempfile.TemporaryDirectory() as cache:
        base_cold = _fresh(_BASE_CODE, bench_dir, SPEED_BASE, _BASE_NAME, cache=cache)
        base_cached = _fresh(_BASE_CODE, bench_dir, SPEED_BASE, _BASE_NAME, cache=cache)
    return {
        **this,
        "repeats": repeats,
        "groups_alone": alone,
        COMPILE_BASE: compile_base,
        SPEED_BASE: {"cold_compile_seconds": round(base_cold["wall"], 3),
                     "cold_compile_cpu_seconds": round(base_cold["cpu"], 3),
                     "kernels_seconds_in_order": _rounded(base_cold["kernels"]),
                     "cached_load_seconds": round(base_cached["wall"], 3)},
        "target_seconds": 2.0,
        "note": "compiled.PRODUCT (what an RPSM estimate through a rig uses) in a background thread, medians of "
                "`repeats` fresh processes with an empty cache each: every estimate takes the numpy path for a group "
                f"until that group is usable; first_groups_seconds: until {' and '.join(FIRST_GROUPS)} (compiled "
                "first) serve, the per-frame time then is vs_acb2ad8's this_commit_first_groups_only; a group's time "
                "in order excludes the callees an earlier group compiled (_project_point, _distort); alone: a fresh "
                "process with an empty cache for that group only (numba's import and first-compile set-up "
                f"included); refine_dp is compiled only where asked for (views without a rig); {COMPILE_BASE}: the "
                f"kernels before the compile-time rewrite, same measurement (its PRODUCT order, all groups needed "
                f"for the fused passes); {SPEED_BASE} compiled all its kernels at once (import = numba import).",
    }


def uptime() -> str:
    """``uptime``'s line (the load the brief asks to note), or '' where there is none."""
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40, help="frames for the fast timings (default 40)")
    parser.add_argument("--dense-frames", type=int, default=2, help="frames for the dense 16^3 run (default 2)")
    parser.add_argument("--out", default=str(scene.RESULTS / "rpsm_speed.json"))
    parser.add_argument("--only-ratio", action="store_true", help="only the vs_acb2ad8 and numba sections")
    parser.add_argument("--compile-repeats", type=int, default=3, help="cold compiles per commit (default 3)")
    args = parser.parse_args()
    scene.require_shared()
    rig = scene.load_rig("S11")
    walk = np.load(scene.MOCAP / "h36m_S11_walking_1.npz", allow_pickle=False)["joints_3d_mm"] / 1000.0
    poses = walk[np.linspace(0, len(walk) - 1, args.frames).astype(int)]
    views = scene.crops(rig, poses, seed=1)
    maps = scene.render(views, jitter_px=5.0, seed=2)
    priors = LimbPriors.default()
    report = {**scene.machine(), "benchmark": "rpsm_speed", "scene": "H36M S11 walking, S11 cameras, 4 views, "
              "17 joints, 64x64 crop heatmaps (5 px jitter)", "load_average_start": scene.machine()["load_average"],
              "uptime_start": uptime()}

    def estimator(config: RpsmConfig, solver=None):
        def run(idx: np.ndarray) -> None:
            estimate_psm(maps[idx], HeatmapViews.from_rig(rig, views.to_heatmap[idx]), priors, config, solver=solver)
        return run

    report["vs_acb2ad8"] = versus_acb2ad8(rig, maps, views, priors, args.frames)
    print(json.dumps(report["vs_acb2ad8"], indent=1), flush=True)
    report["numba"] = numba_warm_times(args.compile_repeats)
    print(report["numba"], flush=True)
    if args.only_ratio:
        report["load_average_end"], report["uptime_end"] = scene.machine()["load_average"], uptime()
        Path(args.out).write_text(json.dumps(report, indent=1) + "\n")
        print(f"wrote {args.out}")
        return
    singles = [np.array([f]) for f in range(args.frames)]
    batches = [np.arange(b, b + 32) % args.frames for b in range(0, 4 * 32, 32)]
    rpsm = RpsmConfig()
    estimator(rpsm)(singles[0])  # warm-up (imports, caches)
    cases = {
        "psm16_rpsm10_single": per_frame(estimator(rpsm), singles),
        "psm16_rpsm10_batch32": per_frame(estimator(rpsm), batches),
        "psm16_single": per_frame(estimator(RpsmConfig(passes=0)), singles),
        "psm32_single": per_frame(estimator(RpsmConfig(bins=32, passes=0)), singles[:10]),
    }
    print(json.dumps(cases, indent=1), flush=True)
    cases["dense16_rpsm10_single"] = per_frame(estimator(rpsm, max_product_dense_grid), singles[:args.dense_frames])
    print(cases["dense16_rpsm10_single"], flush=True)

    rng = np.random.default_rng(3)
    kernels = {}
    for n in (8, 12, 16):
        unary = rng.normal(size=(1, 17, n, n, n)).astype(np.float32)
        b = 2.0 / (n - 1)
        fast = per_frame(lambda _, u=unary, b=b: max_product_grid(u, H36M17, priors.lengths, 0.15, b),
                         [np.zeros(1)] * 5)
        dense = per_frame(lambda _, u=unary, b=b: max_product_dense_grid(u, H36M17, priors.lengths, 0.15, b),
                          [np.zeros(1)] * (2 if n < 16 else 1))
        kernels[f"{n}^3"] = {"fast_ms": fast["ms_per_frame"], "dense_ms": dense["ms_per_frame"],
                             "ratio_dense_over_fast": round(dense["ms_per_frame"] / fast["ms_per_frame"], 1)}
        print(n, kernels[f"{n}^3"], flush=True)
    unary32 = rng.normal(size=(1, 17, 32, 32, 32)).astype(np.float32)
    fast32 = per_frame(lambda _: max_product_grid(unary32, H36M17, priors.lengths, 0.15, 2.0 / 31), [np.zeros(1)] * 5)
    sizes = np.array([8, 12, 16], float)
    dense_ms = np.array([kernels[f"{n}^3"]["dense_ms"] for n in (8, 12, 16)])
    exponent = float(np.polyfit(np.log(sizes[1:]), np.log(dense_ms[1:]), 1)[0])
    dense32 = float(dense_ms[-1] * 2.0 ** 6)  # the M^2 = N^6 table cost, from the measured 16^3
    kernels["32^3"] = {"fast_ms": fast32["ms_per_frame"], "dense_ms_extrapolated": round(dense32, 1),
                       "ratio_dense_over_fast": round(dense32 / fast32["ms_per_frame"], 1),
                       "note": f"dense not run at 32^3 (1 GiB boolean table per limb); extrapolated as 16^3 x 2^6; "
                               f"measured 12^3 -> 16^3 exponent {exponent:.2f}"}
    report["kernels_t0"] = kernels

    dense_frame_ms = cases["dense16_rpsm10_single"]["ms_per_frame"]
    dense_cpu_ms = cases["dense16_rpsm10_single"]["cpu_ms_per_frame"]
    for name in ("psm16_rpsm10_single", "psm16_rpsm10_batch32"):
        cases[name]["ratio_dense_over_fast"] = round(dense_frame_ms / cases[name]["ms_per_frame"], 1)
        cases[name]["cpu_ratio_dense_over_fast"] = round(dense_cpu_ms / cases[name]["cpu_ms_per_frame"], 1)
    psm32_dense = dense32 + cases["psm32_single"]["ms_per_frame"] - fast32["ms_per_frame"]
    cases["psm32_single"]["ratio_dense_over_fast"] = round(psm32_dense / cases["psm32_single"]["ms_per_frame"], 1)
    cases["psm32_single"]["ratio_note"] = "dense 32^3 pipeline estimated: extrapolated dense kernel + the rest"
    report["cases"] = cases

    with tempfile.TemporaryDirectory() as tmp:
        lift = {m: lift_case(walk[:1000], m, Path(tmp)) for m in ("triangulate", "psm", "rpsm")}
    for m in ("psm", "rpsm"):
        lift[m]["ratio_over_dense_estimate"] = round(lift[m]["frames_per_second"] * dense_frame_ms / 1000.0, 1)
    lift["note"] = ("dense lift on 1,000 frames would take ~1000 x the dense per-frame time; the ratio is "
                    "fps x dense seconds per frame")
    report["lift_1000_frames"] = lift
    report["targets"] = {"psm16_rpsm10_ms": 20, "psm32_ms": 300, "lift_rpsm_fps": 50}
    report["load_average_end"], report["uptime_end"] = scene.machine()["load_average"], uptime()
    Path(args.out).write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps(lift, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
