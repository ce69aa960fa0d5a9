"""`mvpose priors`: learn limb-length priors (mean and spread of every bone) from 3D ground truth.

    mvpose priors --motion A.npz [B.npz ...] [--bag BAG ...] --out priors.yaml [--min-std 0.005]

Sources: motion clips (``joints_3d_mm``, converted to metres) and the
``/human_pose_3d/ground_truth`` of bags in the mvpose layout. Poses of all
sources are pooled (H36M17 joint order); NaN joints are skipped.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["register", "run", "collect_poses"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``priors``."""
    parser = subparsers.add_parser("priors", help="learn limb-length priors from motion clips or bag ground truth",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--motion", nargs="+", default=[], help="motion .npz files (joints_3d_mm) or 'builtin'")
    parser.add_argument("--bag", nargs="+", default=[], help="bags with /human_pose_3d/ground_truth")
    parser.add_argument("--out", required=True, help="output priors YAML")
    parser.add_argument("--min-std", type=float, default=0.0, help="floor on each bone's std, metres (default 0)")
    parser.set_defaults(func=run)


def collect_poses(motions: list[str], bags: list[str]) -> np.ndarray:
    """(F, 17, 3) metres pooled from motion clips and bag ground truth."""
    from mvpose_ros.io.bag_reader import BagReader
    from mvpose_ros.io.synthetic import load_motion

    poses = [load_motion(path).joints for path in motions]
    for bag in bags:
        with BagReader(bag) as reader:
            truth = [f.joints_3d for f in reader.frames() if f.joints_3d is not None]
        if not truth:
            raise MvposeError(f"bag '{bag}' holds no /human_pose_3d/ground_truth")
        poses.append(np.stack(truth))
    if not poses:
        raise MvposeError("give at least one --motion file or --bag")
    return np.concatenate(poses)


def run(args: argparse.Namespace) -> int:
    """Learn the priors and write them."""
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors

    poses = collect_poses(args.motion, args.bag)
    sources = ", ".join([*args.motion, *args.bag])
    priors = LimbPriors.from_poses(poses, source=sources).with_min_std(args.min_std)
    priors.save(args.out)
    print(f"wrote limb priors from {len(poses)} poses to {args.out}", file=sys.stderr)
    return 0
