"""`mvpose priors`: learn limb-length priors (mean and spread of every bone) from 3D ground truth.

    mvpose priors [BAG_OR_DIR ...] [--motion A.npz ...] [--bag BAG ...] --out priors.yaml [--min-std 0.005]
                  [--split train|test] [--dataset h36m|totalcapture]

Sources: motion clips (``joints_3d_mm``, converted to metres) and the
``/human_pose_3d/ground_truth`` of bags in the mvpose layout (a folder: every bag
below it). Poses of all sources are pooled (H36M17 joint order); NaN joints are
skipped. ``--split train`` keeps only the frames of the dataset's standard training
split (Human3.6M: S1, S5, S6, S7, S8; Total Capture: subjects 1-3 on ROM1-3, walking1,3,
freestyle1-2, acting1-2), so priors for a test-set evaluation never see the test subjects.
The dataset of each bag is read from its metadata (``source``, as the converters write it)
unless ``--dataset`` names it.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``priors``."""
    parser = subparsers.add_parser("priors", help="learn limb-length priors from motion clips or bag ground truth",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sources", nargs="*", metavar="BAG_OR_DIR", help="bags, or folders holding bags")
    parser.add_argument("--motion", nargs="+", default=[], help="motion .npz files (joints_3d_mm) or 'builtin'")
    parser.add_argument("--bag", nargs="+", default=[], help="bags with /human_pose_3d/ground_truth")
    parser.add_argument("--out", required=True, help="output priors YAML")
    parser.add_argument("--min-std", type=float, default=0.0, help="floor on each bone's std, metres (default 0)")
    parser.add_argument("--split", choices=["train", "test"], help="only the frames of the dataset's standard split")
    parser.add_argument("--dataset", choices=["h36m", "totalcapture"],
                        help="dataset of the bags for --split (default: from each bag's metadata)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Learn the priors and write them."""
    from mvpose_ros.io.priors_sources import learn_priors

    count = learn_priors(args.motion, [*args.sources, *args.bag], args.out, args.min_std, args.split, args.dataset)
    print(f"wrote limb priors from {count} poses to {args.out}", file=sys.stderr)
    return 0
