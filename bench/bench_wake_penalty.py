"""What one RPSM estimate costs when it follows an idle gap, as in the graph, against back to back.

In the graph rpsm_node sleeps between sets; on this VM a thread that wakes from idle runs the same
numpy/torch code 10-90 % slower than one that never stopped, depending on the moment (three runs on
2026-12-13: 1.12-1.27x, 1.36-1.40x, 1.8-1.9x). In one-off checks (not committed) pure-Python loops
barely slowed down while memory-heavy numpy work did, pinning the process to one CPU or spinning for
3 ms before the estimate did not help, and neither did the heap tuning of ``ros.heap``: the host's
power and memory state is the likely cause. The core benchmarks run estimates back to back, so this
says how far their per-set figures are from what a node at a given rate sees. Same scene as
bench_graph's core baseline (H36M S9 rig, 64x64 ground-truth heatmaps of the shipped motion clip,
rpsm_node's default parameters).

Run: ``.venv/bin/python bench/bench_wake_penalty.py`` (about 30 s). Writes
``bench/results/wake_penalty.json``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write_result  # noqa: E402

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.geometry.camera import CameraRig  # noqa: E402
from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth  # noqa: E402
from mvpose_ros.core.pose3d.estimate import estimate_pose  # noqa: E402
from mvpose_ros.core.pose3d.limb_priors import LimbPriors  # noqa: E402
from mvpose_ros.io.synthetic import load_motion  # noqa: E402
from mvpose_ros.ros.graph_params import RPSM_PARAMS, rpsm_config  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "wake_penalty.json"
GAPS_MS = (0, 5, 15, 33)
CALLS = 80


def main() -> int:
    rig = CameraRig(tuple(heatmap_camera(c, 64, 64) for c in load_shipped_rig("h36m_S9")))
    motion = load_motion()
    config = rpsm_config({spec.name: spec.default for spec in RPSM_PARAMS})  # what rpsm_node runs by default
    priors = LimbPriors.default()
    maps = [render_ground_truth(motion.joints[k * 25], rig, 2.0) for k in range(8)]
    for m in maps:
        estimate_pose(m, rig, "rpsm", config, priors)
    results = {}
    for _ in range(2):  # twice, interleaved, so a slow phase of the host shows as disagreement
        for gap in GAPS_MS:
            times = []
            for k in range(CALLS):
                if gap:
                    time.sleep(gap / 1e3)
                start = time.perf_counter()
                estimate_pose(maps[k % len(maps)], rig, "rpsm", config, priors)
                times.append(time.perf_counter() - start)
            results.setdefault(f"gap_{gap}ms", []).append(float(np.median(times) * 1e3))
    back_to_back = float(np.mean(results["gap_0ms"]))
    summary = {name: {"median_ms_per_round": v, "ratio_to_back_to_back": float(np.mean(v)) / back_to_back}
               for name, v in results.items()}
    write_result(OUT, {"benchmark": "wake_penalty", "calls_per_round": CALLS,
                                       "method": "rpsm 16^3 + 10 passes (rpsm_node defaults)", "results": summary})
    for name, row in summary.items():
        print(name, row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
