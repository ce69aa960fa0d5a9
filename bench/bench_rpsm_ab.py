"""The RPSM estimate of this tree against an earlier revision, alternated in one run (the host is noisy).

Times ``estimate_pose`` with rpsm_node's default parameters on the scene of bench_graph's core
baseline (H36M S9 rig, 64x64 ground-truth heatmaps of the shipped motion clip), one set per call,
in fresh subprocesses: ``--rounds`` times the baseline revision (checked out with ``git worktree``
into a temporary folder), then this tree. Also checks that both give the same joints.

Run: ``.venv/bin/python bench/bench_rpsm_ab.py --baseline REV`` (about a minute). Writes
``bench/results/rpsm_ab.json``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write_result  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "bench" / "results" / "rpsm_ab.json"

CHILD = """
import json, sys, time
import numpy as np
from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.pose3d.estimate import estimate_pose
from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.io.synthetic import load_motion
from mvpose_ros.ros.graph_params import RPSM_PARAMS, rpsm_config
rig = CameraRig(tuple(heatmap_camera(c, 64, 64) for c in load_shipped_rig("h36m_S9")))
motion = load_motion()
config = rpsm_config({spec.name: spec.default for spec in RPSM_PARAMS})
priors = LimbPriors.default()
maps = [render_ground_truth(motion.joints[k * 25], rig, 2.0) for k in range(8)]
joints = [estimate_pose(m, rig, "rpsm", config, priors)[0].tolist() for m in maps]
times = []
for k in range(int(sys.argv[1])):
    start = time.perf_counter()
    estimate_pose(maps[k % len(maps)], rig, "rpsm", config, priors)
    times.append(time.perf_counter() - start)
print(json.dumps({"ms_median": 1e3 * float(np.median(times)), "joints": joints}))
"""


def time_tree(tree: Path, calls: int) -> dict:
    done = subprocess.run([sys.executable, "-c", CHILD, str(calls)], cwd=tree, capture_output=True, text=True,
                          check=True, env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"})
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="git revision to compare against")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--calls", type=int, default=80)
    args = parser.parse_args()
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True,
                          check=True).stdout.strip()
    base = subprocess.run(["git", "rev-parse", args.baseline], cwd=REPO, capture_output=True, text=True,
                          check=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "baseline"
        subprocess.run(["git", "worktree", "add", "--detach", str(old), base], cwd=REPO, check=True,
                       capture_output=True)
        try:
            rows: dict[str, list] = {"baseline": [], "this_tree": []}
            for _ in range(args.rounds):
                rows["baseline"].append(time_tree(old, args.calls))
                rows["this_tree"].append(time_tree(REPO, args.calls))
                print({k: round(v[-1]["ms_median"], 2) for k, v in rows.items()}, flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=REPO, check=False)
    ms = {k: [r["ms_median"] for r in v] for k, v in rows.items()}
    drift = float(np.nanmax(np.abs(np.array(rows["baseline"][0]["joints"], float)
                                   - np.array(rows["this_tree"][0]["joints"], float))))
    result = {"benchmark": "rpsm_ab", "baseline_revision": base, "this_revision": head,
              "scene": "H36M S9 rig, 64x64 ground-truth heatmaps of the shipped clip, rpsm_node defaults",
              "calls_per_round": args.calls, "ms_median_per_round": ms,
              "ratio_baseline_over_this": float(np.mean(ms["baseline"]) / np.mean(ms["this_tree"])),
              "max_joint_difference_m": drift}
    write_result(OUT, result)
    print(json.dumps({k: v for k, v in result.items() if k != "ms_median_per_round"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
