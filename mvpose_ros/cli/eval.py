"""`mvpose eval`: offline evaluation straight from bags (no DDS), in the layout of the paper's tables.

    mvpose eval --dataset {h36m,totalcapture,generic} BAG_OR_DIR [--method triangulate|psm|rpsm|all]
                [--corruption none|realistic] [--heatmap-size N] [--sigma S] [--passes T] [--bins N]
                [--source ground_truth|keypoints|blazepose|network] [--checkpoint PT]
                [--crop ground_truth|detector|tracked|whole] [--fusion none|sum|max|learned] [--box-step PX]
                [--split train|test] [--max-frames N] [--out DIR] [--json] [--quiet]

BAG_OR_DIR is one bag (a rosbag2 folder in the mvpose layout) or a folder searched for bags. The 2D
stage is the graph's (fusion_node's ``source``). ``ground_truth`` (default): Gaussian heatmaps rendered
from each frame's 3D ground truth through the bag's cameras on a grid covering each image, optionally
corrupted like a real detector (``--corruption realistic``: jitter, an occluded joint, a left/right swap
and a spurious peak; seeded by the capture stamp); ``keypoints``: at the bag's 2D keypoints. A real 2D
stage on the bag's images (raw ``image_raw`` or ``image_raw/compressed``): ``blazepose`` (MediaPipe) or
``network`` (a fusion checkpoint, default the shipped model, on person crops placed by the ground truth
as in the paper's Human3.6M protocol; ``--crop detector`` / ``tracked`` places them without ground truth,
as fusion_node's ``crop`` parameter does: BlazePose's person detector, or the pose tracked from the
previous frames; ``--crop whole`` resizes the whole image). ``--fusion`` fuses the views' heatmaps: the
checkpoint's learned layer (network default), none (blazepose default), or the epipolar Sum / Max, on the
network's own (crop) grids. The 3D stage is rpsm_node's (same core calls).

h36m: MPJPE per action in Table 1's columns (action names from ``/dataset/metadata``); totalcapture:
W2, FS3, A3 for subjects 1-3 and 4-5 (subject/action from the metadata, else the bag name, e.g.
``s4_acting3``); generic: per action label. Every dataset also gets MPJPE after RPSM passes
t = 0, 1, 3, 5, 10 and the 2D stage's JDR per joint group: ``jdr_percent`` over the joints visible in each
view, ``jdr_percent_occluded`` over those inside the image but hidden there (the bag's visibility, e.g. a
rendered occluder), ``jdr_joint_views`` how many each counts. ``--split train|test`` keeps only the frames of
the dataset's standard split (``core.evaluation.splits``). --out writes report.md, report.json and
PNG plots; --json prints the summary as one JSON object.
"""

from __future__ import annotations

import argparse
import json

from mvpose_ros.cli._options import Progress, add_evaluation_options, options_from_args, print_table, stage_from_args
from mvpose_ros.errors import MvposeError

__all__ = ["register", "run"]

_METHOD_NAMES = {"triangulate": ("triangulation",), "triangulation": ("triangulation",), "psm": ("psm",),
                 "rpsm": ("rpsm",), "all": ("triangulation", "psm", "rpsm")}


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``eval``."""
    parser = subparsers.add_parser("eval", help="evaluate triangulation/PSM/RPSM on dataset bags (paper tables)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bags", metavar="BAG_OR_DIR", help="a bag, or a folder holding bags")
    parser.add_argument("--dataset", choices=["h36m", "totalcapture", "generic"], required=True)
    parser.add_argument("--method", choices=list(_METHOD_NAMES), default="all", help="default all")
    parser.add_argument("--max-frames", type=int, default=None, help="evaluate at most this many frames per bag")
    parser.add_argument("--split", choices=["train", "test"],
                        help="only the frames of the dataset's standard split (h36m: train S1,5,6,7,8, test S9,11; "
                             "totalcapture: train S1-3 ROM1-3/walking1,3/freestyle1-2/acting1-2, test S1-5 "
                             "walking2/freestyle3/acting3)")
    parser.add_argument("--out", help="report folder (report.md, report.json, PNG plots)")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_evaluation_options(parser, "none")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate, print, write the report."""
    from mvpose_ros.io.bag_evaluation import evaluate_dataset

    if args.max_frames is not None and args.max_frames < 1:
        raise MvposeError("option --max-frames must be >= 1")
    options = options_from_args(args, _METHOD_NAMES[args.method])
    stage, stage_info = stage_from_args(args)
    try:
        summary = evaluate_dataset(args.bags, args.dataset, options, args.max_frames, Progress(not args.quiet),
                                   args.out, stage=stage, stage_info=stage_info, split=args.split)
    finally:
        if stage is not None:
            stage.close()
    if args.json:
        print(json.dumps(summary))
    else:
        print_table(summary)
        if args.out:
            print(f"report: {summary['report']}")
    return 0
