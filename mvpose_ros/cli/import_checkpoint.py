"""`mvpose import-checkpoint SRC DST`: convert an official multiview-pose checkpoint to the mvpose format."""

from __future__ import annotations

import argparse
import json

from mvpose_ros.core.fusion.checkpoints import convert_official_checkpoint
from mvpose_ros.core.fusion.fusion_layer import DTYPES

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``import-checkpoint`` subcommand."""
    parser = subparsers.add_parser(
        "import-checkpoint",
        help="convert an official cross-view fusion checkpoint to the mvpose format",
        description="Read an official (Microsoft multiview-pose, ResNet) checkpoint with weights_only loading, "
        "map its backbone and fusion weights, load them strictly into the mvpose model and save the "
        "mvpose checkpoint. Prints one JSON line describing what was imported.",
    )
    parser.add_argument("src", help="official checkpoint (.pth / .pth.tar)")
    parser.add_argument("dst", help="mvpose checkpoint to write")
    parser.add_argument("--num-views", type=int, default=4, help="views the fusion layer was trained for (4)")
    parser.add_argument("--fusion-dtype", choices=list(DTYPES), default="float32",
                        help="storage dtype of the fusion matrices (float16/bfloat16 halve their memory)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Import, load strictly, save, print the summary line."""
    print(json.dumps(convert_official_checkpoint(args.src, args.dst, args.num_views, args.fusion_dtype)))
    return 0
