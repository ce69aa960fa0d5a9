"""What ``eval`` and ``demo`` share: the 2D/3D-stage options, the progress line and the short table.

Kept here (not in either subcommand) so that no subcommand module imports another.
"""

from __future__ import annotations

import argparse
import sys
import time

from mvpose_ros.errors import MvposeError

__all__ = ["add_evaluation_options", "options_from_args", "Progress", "print_table"]


def add_evaluation_options(parser: argparse.ArgumentParser, corruption_default: str) -> None:
    """The 2D/3D-stage options shared by ``eval`` and ``demo``."""
    parser.add_argument("--source", choices=["ground_truth", "keypoints"], default="ground_truth",
                        help="2D stage: heatmaps at the projected 3D ground truth (default, as fusion_node) or at "
                             "the bag's 2D keypoints (amplitude = visibility)")
    parser.add_argument("--corruption", choices=["none", "realistic"], default=corruption_default,
                        help=f"2D-stage corruption (default {corruption_default})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the corruption draws (default 0)")
    parser.add_argument("--heatmap-size", type=int, default=64, help="heatmap grid side, px (default 64)")
    parser.add_argument("--sigma", type=float, default=2.0, help="heatmap Gaussian sigma, px (default 2)")
    parser.add_argument("--passes", type=int, default=10, help="RPSM refinement passes (default 10)")
    parser.add_argument("--bins", type=int, default=16, help="PSM grid points per axis (default 16)")
    parser.add_argument("--quiet", action="store_true", help="no progress line")


def options_from_args(args: argparse.Namespace, methods: tuple[str, ...]):
    """``EvalOptions`` from the shared options; MvposeError naming a bad one."""
    from mvpose_ros.core.evaluation.methods import EvalOptions
    from mvpose_ros.core.heatmaps.corruption import Corruption
    from mvpose_ros.core.pose3d.pictorial import RpsmConfig

    if args.heatmap_size < 8 or args.sigma <= 0:
        raise MvposeError("options --heatmap-size must be >= 8 and --sigma > 0")
    corruption = Corruption.realistic(args.seed) if args.corruption == "realistic" else Corruption(seed=args.seed)
    try:
        config = RpsmConfig(bins=args.bins, passes=args.passes)
    except MvposeError as exc:
        raise MvposeError(f"options --bins/--passes: {exc}") from exc
    return EvalOptions(methods=methods, source=args.source, heatmap_size=(args.heatmap_size, args.heatmap_size),
                       sigma=args.sigma, corruption=corruption, config=config)


class Progress:
    """A progress line on stderr, at most every ``period`` s (carriage return on a terminal)."""

    def __init__(self, enabled: bool, period: float = 2.0) -> None:
        self.enabled, self.period = enabled, period
        self.last = 0.0
        self.tty = sys.stderr.isatty()

    def __call__(self, text: str, force: bool = False) -> None:
        now = time.monotonic()
        if not self.enabled or (not force and now - self.last < self.period):
            return
        self.last = now
        print(("\r" if self.tty else "") + text, end="" if self.tty else "\n", file=sys.stderr, flush=True)

    def done(self) -> None:
        if self.enabled and self.tty:
            print(file=sys.stderr)


def print_table(summary: dict, file=sys.stdout) -> None:
    """The short human table: MPJPE and speed per method."""
    print(f"{'method':<14}{'MPJPE (mm)':>12}{'frames/s':>11}", file=file)
    for method, value in summary["methods"].items():
        err = "-" if value["mpjpe_mm"] is None else f"{value['mpjpe_mm']:.1f}"
        fps = "-" if value["frames_per_second"] is None else f"{value['frames_per_second']:.1f}"
        print(f"{method:<14}{err:>12}{fps:>11}", file=file)
