"""Prototype for a planning decision: one RPSM refinement pass compiled with numba, against the numpy pass.

Not part of the product (numba is not a dependency). It answers "what would a compiled pass give": the
same pass (one frame, 17 joints x 27 candidates, 4 H36M S9 views with their distortion, torch-style
bicubic sampling of 64x64 ground-truth heatmaps, exact tree DP over the candidates) written as loops
and compiled, timed alternately with ``pictorial``'s numpy pass in one process; the choices are
compared. Needs numba importable, e.g. ``pip install --target /tmp/nbpkgs numba llvmlite --no-deps``
and ``PYTHONPATH=/tmp/nbpkgs``.

Run: ``PYTHONPATH=/tmp/nbpkgs .venv/bin/python bench/bench_numba_pass.py``. Writes
``bench/results/numba_pass.json``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

try:
    import numba as nb
except ImportError:
    sys.exit("bench_numba_pass needs numba importable (see the module docstring)")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import mean_us, write_result  # noqa: E402

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.geometry.camera import CameraRig  # noqa: E402
from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth  # noqa: E402
from mvpose_ros.core.heatmaps.views import HeatmapViews, UnarySampler, usable_views  # noqa: E402
from mvpose_ros.core.pose3d.limb_priors import LimbPriors  # noqa: E402
from mvpose_ros.core.pose3d.max_product import refine_candidates, refine_pass  # noqa: E402
from mvpose_ros.core.skeleton import H36M17  # noqa: E402
from mvpose_ros.io.synthetic import load_motion  # noqa: E402

rig = CameraRig(tuple(heatmap_camera(c, 64, 64) for c in load_shipped_rig("h36m_S9")))
motion = load_motion()
joints = motion.joints[25][None].astype(np.float64)
maps = render_ground_truth(motion.joints[25], rig, 2.0)[None].astype(np.float32)
usable = usable_views(maps)
views = HeatmapViews.from_rig(rig)
sampler = UnarySampler(maps, usable, "zero")
pri = LimbPriors.default()
frames = np.array([0])


def numpy_pass(joints, cell):
    offs = refine_candidates(3, cell)
    cand = joints[:, :, None, :] + offs
    uv = views.project(cand.reshape(1, -1, 3), frames).reshape(1, -1, 17, 27, 2)
    unary = sampler.mean(uv, "bicubic")
    choice, score = refine_pass(cand, np.log(np.maximum(unary, np.float32(1e-6))), H36M17, pri.lengths, 0.15)
    return joints + offs[choice]


p = rig._stacked
R, t, K = p["R"], p["t"], p["K"]
dist = p["dist"]  # h36m order k1 k2 k3 p1 p2
parents = np.array(H36M17.parents)
order = np.array(H36M17.topological_order)
edge_of_child = np.full(17, -1)
for e, (_, c) in enumerate(H36M17.edges):
    edge_of_child[c] = e
lo2 = np.maximum(pri.lengths - 0.15, 0) ** 2
hi2 = (pri.lengths + 0.15) ** 2
flat_maps = np.ascontiguousarray(maps[0])  # (V, J, H, W)


@nb.njit
def cubic_w(x, A=-0.75):
    x = abs(x)
    if x <= 1.0:
        return ((A + 2) * x - (A + 3)) * x * x + 1
    if x < 2.0:
        return ((A * x - 5 * A) * x + 8 * A) * x - 4 * A
    return 0.0


@nb.njit
def compiled_pass(joints, offs, R, t, K, dist, maps, parents, order, edge_of_child, lo2, hi2):
    V, J, H, W = maps.shape
    C = offs.shape[0]
    logu = np.empty((J, C))
    cand = np.empty((J, C, 3))
    for j in range(J):
        for c in range(C):
            for k in range(3):
                cand[j, c, k] = joints[j, k] + offs[c, k]
    for j in range(J):
        for c in range(C):
            total = 0.0
            for v in range(V):
                X = R[v, 0, 0] * cand[j, c, 0] + R[v, 0, 1] * cand[j, c, 1] + R[v, 0, 2] * cand[j, c, 2] + t[v, 0]
                Y = R[v, 1, 0] * cand[j, c, 0] + R[v, 1, 1] * cand[j, c, 1] + R[v, 1, 2] * cand[j, c, 2] + t[v, 1]
                Z = R[v, 2, 0] * cand[j, c, 0] + R[v, 2, 1] * cand[j, c, 1] + R[v, 2, 2] * cand[j, c, 2] + t[v, 2]
                if Z <= 0:
                    continue
                x, y = X / Z, Y / Z
                r2 = x * x + y * y
                k1, k2, k3, p1, p2 = dist[v, 0], dist[v, 1], dist[v, 2], dist[v, 3], dist[v, 4]
                s = 1 + r2 * (k1 + r2 * (k2 + r2 * k3)) + p1 * y + p2 * x
                xd, yd = x * s + p2 * r2, y * s + p1 * r2
                u = K[v, 0, 0] * xd + K[v, 0, 1] * yd + K[v, 0, 2]
                w = K[v, 1, 1] * yd + K[v, 1, 2]
                u0, w0 = np.floor(u), np.floor(w)
                acc = 0.0
                for dy in range(-1, 3):
                    row = int(w0) + dy
                    if row < 0 or row >= H:
                        continue
                    wy = cubic_w(w - row)
                    for dx in range(-1, 3):
                        col = int(u0) + dx
                        if col < 0 or col >= W:
                            continue
                        acc += wy * cubic_w(u - col) * maps[v, j, row, col]
                total += acc
            logu[j, c] = np.log(max(total / V, 1e-6))
    # tree DP, leaves first
    totals = logu.copy()
    best = np.zeros((J, C), np.int64)
    for i in range(J - 1, 0, -1):
        ch = order[i]
        pa = parents[ch]
        e = edge_of_child[ch]
        for a in range(C):
            m, arg = -np.inf, 0
            for b in range(C):
                d2 = 0.0
                for k in range(3):
                    dd = cand[pa, a, k] - cand[ch, b, k]
                    d2 += dd * dd
                if d2 >= lo2[e] and d2 <= hi2[e] and totals[ch, b] > m:
                    m, arg = totals[ch, b], b
            totals[pa, a] += m
            best[ch, a] = arg
    root = order[0]
    choice = np.zeros(J, np.int64)
    choice[root] = np.argmax(totals[root])
    for i in range(1, J):
        ch = order[i]
        choice[ch] = best[ch, choice[parents[ch]]]
    out = np.empty((J, 3))
    for j in range(J):
        for k in range(3):
            out[j, k] = cand[j, choice[j], k]
    return out


def main() -> int:
    offs = np.ascontiguousarray(refine_candidates(3, 2.0 / 15))
    args = (offs, R, t, K, dist, flat_maps, parents, order, edge_of_child, lo2, hi2)
    start = time.perf_counter()
    compiled_pass(joints[0], *args)
    compile_s = time.perf_counter() - start
    cells = [2.0 / 15 / 2 ** k for k in range(10)]
    difference = max(float(np.abs(numpy_pass(joints, c)[0] - compiled_pass(joints[0], np.ascontiguousarray(
        refine_candidates(3, c)), *args[1:])).max()) for c in cells)
    rounds = {"numpy_us": [], "numba_us": []}
    for _ in range(3):
        rounds["numpy_us"].append(mean_us(lambda: numpy_pass(joints, 2.0 / 15)))
        rounds["numba_us"].append(mean_us(lambda: compiled_pass(joints[0], *args)))
    ratio = float(np.mean(rounds["numpy_us"]) / np.mean(rounds["numba_us"]))
    write_result(Path(__file__).resolve().parent / "results" / "numba_pass.json",
                 {"benchmark": "numba_pass (prototype, numba not a dependency)", "numba": nb.__version__,
                  "first_call_compile_s": compile_s, "us_per_pass": rounds, "ratio_numpy_over_numba": ratio,
                  "max_choice_difference_m_over_10_cell_sizes": difference})
    print(rounds, f"ratio {ratio:.2f}", f"compile {compile_s:.2f} s", f"difference {difference}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
