"""`mvpose train`: train the multi-view pose network (backbone + cross-view fusion) from a YAML config.

    mvpose train --config config/train_small_cpu.yaml [--resume] [--output-dir DIR] [--quiet]
    torchrun --nproc_per_node 4 -m mvpose_ros.cli train --config config/train_h36m_paper.yaml

The config's sections and defaults (the paper's recipe) are described in
``mvpose_ros.training.train``. Outputs go to ``output_dir``: model.pt, last.pt, train_state.pt,
log.jsonl, config.yaml.
"""

from __future__ import annotations

import argparse
import os
import sys

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``train``."""
    parser = subparsers.add_parser("train", help="train the fusion network from a YAML config",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", required=True, help="training YAML")
    parser.add_argument("--output-dir", default=None, help="overrides the config's output_dir")
    parser.add_argument("--resume", action="store_true", help="continue from output_dir/last.pt + train_state.pt")
    parser.add_argument("--quiet", action="store_true", help="no per-step progress lines")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Validate the config, train, report."""
    from mvpose_ros.training.train import load_train_config, train

    cfg = load_train_config(args.config)
    if args.output_dir:
        cfg["output_dir"] = args.output_dir
    result = train(cfg, resume=args.resume, progress=not args.quiet)
    if os.environ.get("RANK", "0") != "0":
        return 0
    print(f"trained {result.steps} steps ({result.epochs} epochs, {result.seconds:.0f} s), final loss "
          f"{result.final_loss:.3e}; model in {result.output_dir / 'model.pt'}", file=sys.stderr)
    return 0
