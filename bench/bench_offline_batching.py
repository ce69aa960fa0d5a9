"""The offline evaluator's 3D stage, batched against frame by frame, alternated in one process (a ratio).

`mvpose eval` / `mvpose demo` solve a chunk of frames at once. Two of their methods had fallen back to one
frame per call: triangulation (one ``estimate_pose`` per frame) and the PSM with a ``LimbTracker``
(``estimate_psm`` solved frame by frame so each frame's limbs join first, which only the RPSM passes need).
Now triangulation is ``estimate.triangulate_heatmaps`` over the chunk and the PSM solves the chunk at once
(its tracker only sets the std). Scene: the demo's (the shipped S11 walking motion through the real H36M
S9 cameras, 64x64 heatmaps, sigma 2, ``Corruption.realistic``), 96 frames, chunks of 32 as the evaluator;
the frame-by-frame forms are run beside the batched ones in the same process, best of 3 each, and must
give the same joints.

Run: ``.venv/bin/python bench/bench_offline_batching.py``. Writes ``bench/results/offline_batching.json``.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from _common import best_time, write_result

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.core.heatmaps.corruption import Corruption, render_corrupted
from mvpose_ros.core.heatmaps.grid import heatmap_camera
from mvpose_ros.core.pose3d.estimate import estimate_pose, triangulate_heatmaps
from mvpose_ros.core.pose3d.limb_online import LimbTracker
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm
from mvpose_ros.io.demo_bag import DEMO_RIG
from mvpose_ros.io.synthetic import load_motion

OUT = Path(__file__).resolve().parents[1] / "bench" / "results" / "offline_batching.json"
FRAMES, CHUNK = 96, 32


def main() -> None:
    rig = load_shipped_rig(DEMO_RIG)
    motion = load_motion("builtin").joints
    poses = motion[np.linspace(0, len(motion) - 1, FRAMES).astype(int)]
    grids = [heatmap_camera(camera, 64, 64) for camera in rig]
    grid_rig = CameraRig(tuple(grids))
    corruption = Corruption.realistic()
    maps = np.stack([render_corrupted(p, list(rig), (64, 64), 2.0, corruption, 10_000_000 * f)
                     for f, p in enumerate(poses)]).astype(np.float32)
    config, priors = RpsmConfig(), LimbPriors.default()
    psm = replace(config, passes=0)
    chunks = [np.arange(a, min(FRAMES, a + CHUNK)) for a in range(0, FRAMES, CHUNK)]

    def tri_frames():
        return np.stack([estimate_pose(m, grids, "triangulation", config, priors)[0] for m in maps])

    def tri_batched():
        return np.concatenate([triangulate_heatmaps(maps[c], grid_rig, config)[0] for c in chunks])

    def psm_frames():
        tracker = LimbTracker(priors)
        return np.stack([estimate_psm(m, grids, priors, psm, tracker=tracker).joints for m in maps])

    def psm_batched():
        tracker = LimbTracker(priors)
        return np.concatenate([estimate_psm(maps[c], grids, priors, psm, tracker=tracker).joints for c in chunks])

    psm_batched()  # numba kernels loaded, caches warm
    pairs = {"triangulation": (tri_frames, tri_batched), "psm": (psm_frames, psm_batched)}
    report = {}
    for name, (frames, batched) in pairs.items():
        same = float(np.nanmax(np.abs(frames() - batched())))
        t_frames, t_batched = [], []
        for _ in range(3):  # alternated, so both see the same load
            t_frames.append(best_time(frames, 1))
            t_batched.append(best_time(batched, 1))
        report[name] = {"frame_by_frame_fps": round(FRAMES / min(t_frames), 1),
                        "batched_fps": round(FRAMES / min(t_batched), 1),
                        "speedup": round(min(t_frames) / min(t_batched), 2),
                        "max_joint_difference_m": same}
    write_result(OUT, {"benchmark": "offline 3D stage: batched vs frame by frame (bench_offline_batching.py)",
                       "frames": FRAMES, "chunk": CHUNK, "scene": f"builtin motion, {DEMO_RIG} cameras, 64x64, "
                       "sigma 2, Corruption.realistic", "methods": report})
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
