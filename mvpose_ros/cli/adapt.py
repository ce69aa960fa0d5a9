"""`mvpose adapt`: adapt the learned fusion layer to a new rig without labels (paper sec. 3.3).

    mvpose adapt --bag RECORDING --out model.pt [--checkpoint MODEL.pt] [--frame-stride 5] [--max-frames N]
                 [--steps 600] [--threshold-px 20] [--min-views 2] [--boxes keypoints|full] [--torch-threads N]
                 [--layer region|dense] [--grid 48] [--band-px 2]

Harvests pseudo labels by multi-view agreement from the checkpoint's backbone (default: the shipped
model), fits a fusion layer for the recording's rig on them (started from the epipolar Sum
operator; by default on fixed region grids, exact for moving crops) and writes the adapted
checkpoint, with the labels beside it (``model.labels.npz``). Steps and what they cost:
``mvpose_ros.training.adapt``.
"""

from __future__ import annotations

import argparse
import sys

from mvpose_ros.cli._options import add_torch_threads_option, torch_threads_from_args

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``adapt``."""
    parser = subparsers.add_parser("adapt", help="adapt the fusion layer to a new rig from pseudo labels",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bag", required=True, help="recording in the mvpose bag layout (images + calibration)")
    parser.add_argument("--out", required=True, help="adapted checkpoint to write")
    parser.add_argument("--checkpoint", default=None, help="starting checkpoint (default: the shipped model)")
    parser.add_argument("--frame-stride", type=int, default=5, help="label every N-th frame (5)")
    parser.add_argument("--max-frames", type=int, default=None, help="label at most this many frames")
    parser.add_argument("--steps", type=int, default=600, help="fusion training steps (600)")
    parser.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate (1e-4)")
    parser.add_argument("--threshold-px", type=float, default=20.0, help="agreement threshold, image px (20)")
    parser.add_argument("--min-views", type=int, default=2, help="agreeing views a joint needs (2)")
    parser.add_argument("--min-peak", type=float, default=0.0, help="ignore detections with a lower heatmap peak")
    parser.add_argument("--boxes", choices=("keypoints", "full"), default="keypoints",
                        help="person crops from the bag's 2D topics (default) or whole-image passes (weak with the "
                             "shipped model: see mvpose_ros.training.adapt)")
    parser.add_argument("--input-size", type=int, default=128, help="network input side, px (128)")
    parser.add_argument("--layer", choices=("region", "dense"), default="region",
                        help="fusion on fixed region grids with the epipolar band (default) or dense on the mean crop")
    parser.add_argument("--grid", type=int, default=48, help="region grid side, cells (48)")
    parser.add_argument("--band-px", type=float, default=2.0, help="epipolar band half width, grid px (2)")
    add_torch_threads_option(parser, aliases=("--threads",))
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Adapt and report."""
    from mvpose_ros.training.adapt import adapt_rig

    threads = torch_threads_from_args(args)
    r = adapt_rig(args.bag, args.out, args.checkpoint, args.input_size, args.threshold_px, args.min_views,
                  args.min_peak, args.boxes, args.frame_stride, args.max_frames, args.steps, args.lr,
                  threads=threads, layer=args.layer, grid=args.grid, band_px=args.band_px)
    print(f"labelled {r.frames_labelled} frames (rejected {100 * r.rejected_share:.1f}% of joint-views), trained "
          f"the fusion {r.steps} steps on {r.frames_trained}; {r.seconds:.0f} s (harvest {r.harvest_s:.0f}, "
          f"heatmaps {r.maps_s:.0f}, fit {r.fit_s:.0f}); wrote {r.out} and {r.labels}", file=sys.stderr)
    return 0
