"""`mvpose priors`: learn limb-length priors (mean and spread of every bone) from 3D ground truth.

    mvpose priors --motion A.npz [B.npz ...] [--bag BAG ...] --out priors.yaml [--min-std 0.005]

Sources: motion clips (``joints_3d_mm``, converted to metres) and the
``/human_pose_3d/ground_truth`` of bags in the mvpose layout. Poses of all
sources are pooled (H36M17 joint order); NaN joints are skipped.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``priors``."""
    parser = subparsers.add_parser("priors", help="learn limb-length priors from motion clips or bag ground truth",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--motion", nargs="+", default=[], help="motion .npz files (joints_3d_mm) or 'builtin'")
    parser.add_argument("--bag", nargs="+", default=[], help="bags with /human_pose_3d/ground_truth")
    parser.add_argument("--out", required=True, help="output priors YAML")
    parser.add_argument("--min-std", type=float, default=0.0, help="floor on each bone's std, metres (default 0)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Learn the priors and write them."""
    from mvpose_ros.io.priors_sources import learn_priors

    count = learn_priors(args.motion, args.bag, args.out, args.min_std)
    print(f"wrote limb priors from {count} poses to {args.out}", file=sys.stderr)
    return 0
