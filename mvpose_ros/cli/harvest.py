"""`mvpose harvest`: pseudo 2D labels for a new rig from a single-view model (paper sec. 3.3).

    mvpose harvest --bag BAG --checkpoint MODEL.pt --out labels.npz [--threshold-px 20] [--min-views 2]
                   [--boxes keypoints|full] [--min-peak 0] [--input-size 128] [--max-frames N]

Runs the checkpoint's backbone (no fusion) on every view, triangulates, keeps joints whose detections
agree across views within --threshold-px (image pixels) and writes the label .npz described in
``mvpose_ros.training.harvest`` (weight 0 for the rest). Then train the fusion for this rig:
``mvpose train`` with ``data: {source: bag, bags: [BAG], labels: [labels.npz]}``.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``harvest``."""
    parser = subparsers.add_parser("harvest", help="pseudo labels for a new rig by multi-view agreement",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bag", required=True, help="bag in the mvpose layout")
    parser.add_argument("--checkpoint", required=True, help="project checkpoint; its backbone is the 2D model")
    parser.add_argument("--out", required=True, help="output labels .npz")
    parser.add_argument("--threshold-px", type=float, default=20.0, help="agreement threshold, image px (20)")
    parser.add_argument("--min-views", type=int, default=2, help="agreeing views a joint needs (2)")
    parser.add_argument("--boxes", choices=("keypoints", "full"), default="keypoints",
                        help="person crops from the bag's 2D topics (default) or a whole-image first pass")
    parser.add_argument("--min-peak", type=float, default=0.0, help="ignore detections with a lower heatmap peak")
    parser.add_argument("--input-size", type=int, default=128, help="network input side, px (128)")
    parser.add_argument("--max-frames", type=int, default=None, help="label at most this many frames")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Harvest and write the labels."""
    from mvpose_ros.training.harvest import harvest_with_checkpoint

    result = harvest_with_checkpoint(args.bag, args.checkpoint, args.out, args.input_size, args.threshold_px,
                                     args.min_views, args.boxes, args.max_frames, args.min_peak)
    print(f"labelled {len(result.stamps_ns)} frames; rejected {100 * result.rejected_share:.1f}% of joint-views "
          f"(threshold {args.threshold_px} px); wrote {args.out}", file=sys.stderr)
    return 0
