"""`mvpose detect BAG`: BlazePose on a dataset bag's images, optionally 3D poses from them, offline.

    mvpose detect BAG --out DETECTIONS.npz [--poses POSES_BAG] [--method association|triangulation|robust|rpsm]

``--out`` holds the detections in the cache format of ``mvpose quality --cache`` (keys (N, 2) = capture
stamp ns and camera index, points (N, 17, 2) px, confidence (N, 17)); an existing file is reused, so a
second run costs no detector time. ``--poses`` writes a bag with ``/human_pose_3d`` (PoseArray per
frame, world metres, header stamp = capture stamp) and ``/rig/calibration``, the layout ``mvpose
quality`` reads: ``mvpose quality POSES_BAG --input BAG --cache DETECTIONS.npz``.

Methods: ``association`` (default) keeps the views that agree on the person (``core.people.association``,
per-view median reprojection < 30 px) and triangulates them; ``triangulation`` uses every confident
view (DLT); ``robust`` rejects per joint (``triangulate_robust``); ``rpsm`` renders the detections as
heatmaps (1/10 of the image, sigma 2) and runs the recursive PSM with the default limb priors on the
views association kept.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mvpose_ros.stages.offline_poses import METHODS

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``detect`` subcommand."""
    p = subparsers.add_parser("detect", help="BlazePose 2D detections (and 3D poses) of a dataset bag, offline",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("bag", type=Path, metavar="BAG", help="dataset bag (mvpose layout, e.g. from `convert video`)")
    p.add_argument("--out", type=Path, required=True, help="detections .npz (reused when it exists)")
    p.add_argument("--poses", type=Path, default=None, help="write /human_pose_3d into this new bag")
    p.add_argument("--method", choices=METHODS, default="association")
    p.add_argument("--estimate-offsets", type=int, default=None, metavar="MAX_SHIFT",
                   help="estimate per-camera frame offsets (searching up to MAX_SHIFT frames) for "
                        "`mvpose convert video --offsets` from the detections' multi-view agreement")
    p.add_argument("--json", action="store_true", help="print a one-line JSON summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Detect, optionally estimate and write poses, print a summary."""
    from mvpose_ros.stages.offline_poses import detect_poses

    summary = detect_poses(args.bag, args.out, args.poses, args.method, args.estimate_offsets)
    print(json.dumps(summary) if args.json else "  ".join(f"{k}: {v}" for k, v in summary.items()))
    return 0
