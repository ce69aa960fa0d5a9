"""2D joint detection rate (JDR) of single-view vs cross-view-fused heatmaps on a held-out clip and an unseen rig.

    nice -n 10 .venv/bin/python bench/eval_fusion_jdr.py [--work DIR] [--groups N]

Model: the committed checkpoint (``bench/train_small_model.py``): its backbone gives the single-view
heatmaps; fused with the training-free epipolar Sum and Max, the learned geometry-conditioned band
fusion of the checkpoint, and the learned dense fusion (``DIR/dense/model.pt``, rig-bound, when present).
Held-out data: ``h36m_S11_walking_1`` (never trained on) through the Human3.6M rig with 4 occluders;
unseen rig: the Pose2Sim 4-camera rig (portrait 1080x1920), the same clip walked in place at the rig's
centre. JDR: a joint is detected when its peak, mapped back to image pixels, is within 0.5 head sizes
(2 x neck-to-head in the image) of the truth; "occluded": joints inside the image that an occluder hides
in that view. Writes ``bench/results/fusion_jdr.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.evaluation.metrics import head_size_from_joints, jdr, jdr_report
from mvpose_ros.core.fusion.checkpoints import load_checkpoint
from mvpose_ros.core.fusion.geometric import EpipolarFusion
from mvpose_ros.core.fusion.inputs import CropSpec
from mvpose_ros.core.heatmaps.maps import apply_affine, argmax_subpixel, invert_affine
from mvpose_ros.io.synthetic import Motion, SyntheticScene, load_motion, place_occluders
from mvpose_ros.training.dataset import MultiViewDataset

ROOT = Path(__file__).resolve().parents[1]
CLIP = ROOT.parent / "shared" / "data" / "mocap" / "h36m_S11_walking_1.npz"
CHECKPOINT = ROOT / "mvpose_ros" / "data" / "models" / "fusion_small_h36m.pt"
SPEC = CropSpec(input_size=128, heatmap_size=32)


def rig_centre(rig) -> np.ndarray:
    """(2,) floor point closest (least squares) to every camera's optical axis."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for cam in rig:
        d = cam.R[2] / np.linalg.norm(cam.R[2])
        P = np.eye(3) - np.outer(d, d)
        A, b = A + P, b + P @ cam.center
    return np.linalg.solve(A, b)[:2]


def in_place(motion: Motion, centre: np.ndarray) -> Motion:
    """The clip walked on the spot: each frame's pelvis moved over ``centre`` (x, y)."""
    joints = motion.joints.copy()
    joints[..., :2] += centre - joints[:, :1, :2]
    return replace(motion, joints=joints, name=motion.name + "_in_place")


def evaluate(model, dense, scene: SyntheticScene, groups: int) -> dict:
    """JDR tables of every method on ``groups`` frames of ``scene``."""
    stride = max(1, scene.motion.num_frames // groups)
    data = MultiViewDataset.from_scene(scene, scene.frame_indices(groups, stride), SPEC)
    with torch.no_grad():
        images = torch.stack([data[i]["images"] for i in range(len(data))])
        flat = torch.cat([model.backbone(images[k:k + 8].flatten(0, 1)) for k in range(0, len(data), 8)])
        before = flat.reshape(len(data), data.num_views, *flat.shape[1:])
        methods = {"Single": before}
        fusions = {"Sum": EpipolarFusion(data.num_views, (32, 32), reduce="sum"),
                   "Max": EpipolarFusion(data.num_views, (32, 32), reduce="max"), "Band (learned)": model.fusion}
        for name, fusion in fusions.items():
            out = []
            for i in range(len(data)):
                fusion.set_cameras(data.heatmap_cameras(i))
                out.append(fusion(before[i:i + 1]))
            methods[name] = torch.cat(out)
        if dense is not None:
            methods["Dense (learned)"] = dense.fusion(before)
    truth = data.keypoints_2d  # (N, V, J, 2) image px, NaN outside the image
    head = head_size_from_joints(truth)
    hidden = ~data.visibility & np.isfinite(truth).all(-1)
    result = {"groups": len(data), "views": data.num_views, "occluded_share": float(hidden.mean()),
              "median_head_px": float(np.nanmedian(head)), "methods": {}}
    for name, maps in methods.items():
        uv, _ = argmax_subpixel(maps.numpy())
        pred = apply_affine(invert_affine(data.heatmap_affines), uv)
        all_rates = jdr(pred, truth, head)
        occ_rates = jdr(pred, truth, head, visible=hidden)
        result["methods"][name] = {"all": jdr_report(all_rates), "occluded": jdr_report(occ_rates),
                                   "overall_all_joints": float(np.mean(jdr_hits(pred, truth, head, None))),
                                   "overall_occluded": float(np.mean(jdr_hits(pred, truth, head, hidden)))}
    return result


def jdr_hits(pred: np.ndarray, truth: np.ndarray, head: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """Hit (1) / miss (0) of every valid (group, view, joint) entry (pooled JDR, not a mean of joints)."""
    valid = np.isfinite(truth).all(-1) & np.isfinite(head)[..., None] & (True if mask is None else mask)
    error = np.linalg.norm(pred - truth, axis=-1)
    return (np.nan_to_num(error, nan=np.inf) <= 0.5 * head[..., None])[valid].astype(float)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", default="/tmp/mvpose_fusion_train", help="training folder (dense model)")
    parser.add_argument("--groups", type=int, default=120, help="test frames per rig")
    parser.add_argument("--checkpoint", default=str(CHECKPOINT), help="band-fusion checkpoint to evaluate")
    parser.add_argument("--out", default=str(ROOT / "bench" / "results" / "fusion_jdr.json"), help="result JSON")
    args = parser.parse_args()
    torch.set_num_threads(2)
    t0 = time.perf_counter()
    checkpoint = Path(args.checkpoint)
    model = load_checkpoint(checkpoint)
    dense_path = Path(args.work) / "dense" / "model.pt"
    dense = load_checkpoint(dense_path) if dense_path.is_file() else None
    motion = load_motion(CLIP)
    h36m = load_shipped_rig("h36m_S9")
    held_out = evaluate(model, dense, SyntheticScene(h36m, motion, place_occluders(4, motion, h36m, seed=100)),
                        args.groups)
    p2s = load_shipped_rig("pose2sim_single")
    walk = in_place(motion, rig_centre(p2s))
    unseen = evaluate(model, None, SyntheticScene(p2s, walk, place_occluders(4, walk, p2s, seed=101)), args.groups)
    result = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"), "machine": platform.node(),
        "cpu_count": os.cpu_count(), "load_average_1min": os.getloadavg()[0],
        "python": platform.python_version(), "numpy": np.__version__,
        "torch": torch.__version__, "checkpoint": checkpoint.name,
        "checkpoint_bytes": checkpoint.stat().st_size, "dense_model": str(dense_path) if dense else None,
        "metric": "JDR @ 0.5 head size (2 x neck-head, image px), per joint group (mean of l/r)",
        "held_out": {"clip": CLIP.stem, "rig": "h36m_S9", **held_out},
        "unseen_rig": {"clip": CLIP.stem + " (walked in place)", "rig": "pose2sim_single",
                       "note": "dense fusion is tied to the training rig's pixel grids: not applicable", **unseen},
        "eval_s": round(time.perf_counter() - t0, 1),
    }
    out = Path(args.out)
    out.write_text(json.dumps(result, indent=2) + "\n")
    for title, block in (("held-out clip, H36M rig", held_out), ("unseen rig Pose2Sim", unseen)):
        print(f"{title}: {block['groups']} groups, occluded share {block['occluded_share']:.3f}")
        for name, r in block["methods"].items():
            print(f"  {name:16s} all {r['overall_all_joints']:.3f}  occluded {r['overall_occluded']:.3f}")


if __name__ == "__main__":
    main()
