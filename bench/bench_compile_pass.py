"""Prototype for a planning decision: one RPSM refinement pass under ``torch.compile``, against the numpy pass.

The companion of ``bench_numba_pass.py`` (same pass, same inputs: one frame, 17 joints x 27 candidates,
4 H36M S9 views with their distortion, bicubic sampling of 64x64 ground-truth heatmaps, exact tree DP),
but with no new dependency: torch is one already, and ``torch.compile`` (inductor) turns a function of
tensor operations into generated C++ with gcc. The pass is written as whole-tensor operations (no loops
over bins), compiled once, and timed alternately with ``pictorial``'s numpy pass in one process; the
chosen positions are compared over the 10 cell sizes of a 10-pass estimate. Also reported: the first
call's compile time (what a node would pay at start without inductor's on-disk cache) and the eager
(uncompiled) torch pass.

Run: ``.venv/bin/python bench/bench_compile_pass.py`` (a few minutes, mostly compiling). Writes
``bench/results/compile_pass.json``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import mean_us, write_result  # noqa: E402

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.geometry.camera import CameraRig  # noqa: E402
from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth  # noqa: E402
from mvpose_ros.core.heatmaps.views import HeatmapViews, UnarySampler, usable_views  # noqa: E402
from mvpose_ros.core.pose3d.limb_priors import LimbPriors  # noqa: E402
from mvpose_ros.core.pose3d.max_product import _refine_tree, refine_candidates, refine_pass  # noqa: E402
from mvpose_ros.core.skeleton import H36M17  # noqa: E402
from mvpose_ros.io.synthetic import load_motion  # noqa: E402

EPSILON = 0.15
rig = CameraRig(tuple(heatmap_camera(c, 64, 64) for c in load_shipped_rig("h36m_S9")))
motion = load_motion()
joints = motion.joints[25][None].astype(np.float64)
maps = render_ground_truth(motion.joints[25], rig, 2.0)[None].astype(np.float32)
views = HeatmapViews.from_rig(rig)
sampler = UnarySampler(maps, usable_views(maps), "zero")
priors = LimbPriors.default()
tree = _refine_tree(H36M17, tuple(np.asarray(priors.lengths, dtype=np.float64).tolist()), EPSILON)
frames = np.array([0])


def numpy_pass(joints: np.ndarray, cell: float) -> np.ndarray:
    offsets = refine_candidates(3, cell)
    cand = joints[:, :, None, :] + offsets
    uv = views.project(cand.reshape(1, -1, 3), frames).reshape(1, -1, 17, 27, 2)
    unary = sampler.mean(uv, "bicubic")
    choice, _ = refine_pass(cand, np.log(np.maximum(unary, np.float32(1e-6))), H36M17, priors.lengths, EPSILON)
    return (joints + offsets[choice])[0]


stacked = rig._stacked
assert all(c.dist_model == "h36m" for c in rig), "the torch pass below writes out the H36M distortion only"
T = {name: torch.as_tensor(np.asarray(stacked[name], dtype=np.float64)) for name in ("R", "t", "K", "dist")}
MAPS = torch.from_numpy(np.ascontiguousarray(maps[0]))  # (V, J, H, W)
PARENTS, CHILDREN = torch.from_numpy(tree.parents), torch.from_numpy(tree.children)
LO2, HI2 = torch.from_numpy(tree.lo2[:, 0, 0]), torch.from_numpy(tree.hi2[:, 0, 0])
LEVELS = [(start, stop, torch.from_numpy(ch), torch.from_numpy(pa)) for start, stop, ch, pa, _ in tree.levels]
ROOT = H36M17.root


def torch_pass(joints: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
    """(J, 3) joints and (C, 3) offsets -> (J, 3) chosen candidates: unary from the 4 views, then the tree DP."""
    V, J, H, W = MAPS.shape
    cand = joints[:, None, :] + offsets[None]  # (J, C, 3)
    cam = torch.einsum("vab,jcb->vjca", T["R"], cand) + T["t"][:, None, None, :]
    z = cam[..., 2]
    x, y = cam[..., 0] / z, cam[..., 1] / z
    k1, k2, k3, p1, p2 = (T["dist"][:, i, None, None] for i in range(5))
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3)) + p1 * y + p2 * x
    xd, yd = x * radial + p2 * r2, y * radial + p1 * r2
    K = T["K"]
    u = K[:, 0, 0, None, None] * xd + K[:, 0, 1, None, None] * yd + K[:, 0, 2, None, None]
    v = K[:, 1, 1, None, None] * yd + K[:, 1, 2, None, None]
    u = torch.where(z > 0, u, torch.full_like(u, -10.0)).clamp(-3.0, W + 2.0)  # behind a camera: off the grid
    v = torch.where(z > 0, v, torch.full_like(v, -10.0)).clamp(-3.0, H + 2.0)
    grid = torch.stack((u * (2.0 / (W - 1)) - 1.0, v * (2.0 / (H - 1)) - 1.0), dim=-1).to(MAPS.dtype)
    sampled = torch.nn.functional.grid_sample(MAPS.reshape(V * J, 1, H, W), grid.reshape(V * J, 1, -1, 2),
                                              mode="bicubic", padding_mode="zeros", align_corners=True)
    unary = sampled.reshape(V, J, -1).mean(dim=0)
    totals = torch.log(torch.clamp(unary, min=1e-6)).to(torch.float64)  # (J, C)
    d2 = ((cand[PARENTS][:, :, None, :] - cand[CHILDREN][:, None, :, :]) ** 2).sum(-1)  # (E, Cp, Cc)
    fits = (d2 >= LO2[:, None, None]) & (d2 <= HI2[:, None, None])
    best = []
    for start, stop, children, parents in LEVELS:
        table = torch.where(fits[start:stop], totals[children][:, None, :], torch.tensor(float("-inf"),
                                                                                          dtype=totals.dtype))
        value, arg = table.max(dim=-1)
        best.append(arg)
        totals = totals.index_add(0, parents, value)
    choice = torch.zeros(J, dtype=torch.int64)
    choice[ROOT] = totals[ROOT].argmax()
    for (_, _, children, parents), arg in zip(reversed(LEVELS), reversed(best)):
        choice[children] = arg.gather(1, choice[parents][:, None])[:, 0]
    return cand[torch.arange(J), choice]


def main() -> int:
    torch.set_num_threads(1)
    cells = [2.0 / 15 / 2**k for k in range(10)]
    tj = torch.from_numpy(joints[0])
    offsets = {c: torch.from_numpy(refine_candidates(3, c).copy()) for c in cells}
    eager_difference = max(float(np.abs(numpy_pass(joints, c) - torch_pass(tj, offsets[c]).numpy()).max())
                           for c in cells)
    compiled = torch.compile(torch_pass, dynamic=False)
    start = time.perf_counter()
    compiled(tj, offsets[cells[0]])
    compile_s = time.perf_counter() - start
    difference = max(float(np.abs(numpy_pass(joints, c) - compiled(tj, offsets[c]).numpy()).max()) for c in cells)
    rounds = {"numpy_us": [], "torch_eager_us": [], "torch_compiled_us": []}
    for _ in range(3):
        rounds["numpy_us"].append(mean_us(lambda: numpy_pass(joints, cells[0])))
        rounds["torch_eager_us"].append(mean_us(lambda: torch_pass(tj, offsets[cells[0]])))
        rounds["torch_compiled_us"].append(mean_us(lambda: compiled(tj, offsets[cells[0]])))
    mean = {k: float(np.mean(v)) for k, v in rounds.items()}
    write_result(Path(__file__).resolve().parent / "results" / "compile_pass.json",
                 {"benchmark": "compile_pass (prototype: torch.compile of one RPSM refinement pass)",
                  "first_call_compile_s": compile_s, "us_per_pass": rounds,
                  "ratio_numpy_over_compiled": mean["numpy_us"] / mean["torch_compiled_us"],
                  "ratio_numpy_over_eager": mean["numpy_us"] / mean["torch_eager_us"],
                  "max_choice_difference_m_over_10_cell_sizes": {"compiled": difference, "eager": eager_difference}})
    print(rounds, f"compile {compile_s:.1f} s", f"difference {difference:.3g} (eager {eager_difference:.3g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
