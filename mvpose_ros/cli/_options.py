"""What the subcommands share: the 2D/3D-stage options of ``eval`` and ``demo``, the ``--torch-threads`` option of
every command that runs a network, the progress line and the short table.

Kept here (not in any subcommand) so that no subcommand module imports another.
"""

from __future__ import annotations

import argparse
import sys
import time

from mvpose_ros.core.cpu_threads import DEFAULT_TORCH_THREADS, check_torch_threads, set_torch_threads
from mvpose_ros.errors import MvposeError

__all__ = ["add_evaluation_options", "add_torch_threads_option", "torch_threads_from_args", "options_from_args",
           "stage_from_args", "Progress", "print_table"]


def add_torch_threads_option(parser: argparse.ArgumentParser, default: int | None = DEFAULT_TORCH_THREADS,
                             default_text: str | None = None, aliases: tuple[str, ...] = ()) -> None:
    """``--torch-threads N``: torch's CPU threads in this process (``core.cpu_threads``)."""
    text = default_text or str(default)
    parser.add_argument("--torch-threads", *aliases, dest="torch_threads", type=int, default=default, metavar="N",
                        help=f"CPU threads of torch's operators (default {text}; torch's own default, one per core, "
                             "spin-waits for cores other processes hold: bench/results/torch_threads.json)")


def torch_threads_from_args(args: argparse.Namespace, apply: bool = True) -> int | None:
    """The checked ``--torch-threads`` (None where the option was left to the parameter file), set for this
    process when ``apply``. MvposeError naming the option for a count below 1.
    """
    count = args.torch_threads
    if count is None:
        return None
    check_torch_threads(count, "option --torch-threads")
    if apply:
        set_torch_threads(count, "option --torch-threads")
    return count


def add_evaluation_options(parser: argparse.ArgumentParser, corruption_default: str) -> None:
    """The 2D/3D-stage options shared by ``eval`` and ``demo``."""
    parser.add_argument("--source", choices=["ground_truth", "keypoints", "blazepose", "network"],
                        default="ground_truth",
                        help="2D stage: heatmaps at the projected 3D ground truth (default, as fusion_node), at the "
                             "bag's 2D keypoints (amplitude = visibility), or a real 2D stage on the bag's images: "
                             "MediaPipe BlazePose, or a fusion network (--checkpoint)")
    parser.add_argument("--checkpoint", help="network source: project checkpoint (default: the shipped model)")
    parser.add_argument("--crop", choices=["ground_truth", "whole", "detector", "tracked"], default="ground_truth",
                        help="network source: person crops around the ground-truth 2D joints (default; the paper's "
                             "H36M protocol and the shipped model's training), the whole image, or crops without "
                             "ground truth as fusion_node's 'crop' makes them: BlazePose's person detector, or the "
                             "pose tracked from the previous frames (detector until one is tracked)")
    parser.add_argument("--fusion", choices=["none", "sum", "max", "learned"], default=None,
                        help="image sources: cross-view fusion of the 2D stage's heatmaps: the checkpoint's learned "
                             "layer (network default), none (blazepose default), or the epipolar Sum / Max")
    parser.add_argument("--box-step", type=float, default=0.0,
                        help="network crops: snap boxes to this many heatmap px (0, default: exact boxes)")
    parser.add_argument("--input-size", type=int, help="network source: square input side, px (default: the "
                                                       "checkpoint's)")
    parser.add_argument("--min-confidence", type=float, default=0.3,
                        help="blazepose source: joints below this visibility get an empty map (default 0.3)")
    parser.add_argument("--corruption", choices=["none", "realistic"], default=None,
                        help=f"corruption of the rendered 2D stages ground_truth/keypoints (default "
                             f"{corruption_default}; none for the image sources)")
    parser.set_defaults(corruption_default=corruption_default)
    parser.add_argument("--seed", type=int, default=0, help="seed of the corruption draws (default 0)")
    parser.add_argument("--heatmap-size", type=int, default=64, help="heatmap grid side, px (default 64)")
    parser.add_argument("--sigma", type=float, default=2.0, help="heatmap Gaussian sigma, px (default 2)")
    parser.add_argument("--passes", type=int, default=10, help="RPSM refinement passes (default 10)")
    parser.add_argument("--bins", type=int, default=16, help="PSM grid points per axis (default 16)")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    add_torch_threads_option(parser)


def options_from_args(args: argparse.Namespace, methods: tuple[str, ...]):
    """``EvalOptions`` from the shared options; MvposeError naming a bad one."""
    from mvpose_ros.core.evaluation.methods import EvalOptions
    from mvpose_ros.core.heatmaps.corruption import Corruption
    from mvpose_ros.core.pose3d.pictorial import RpsmConfig

    if args.heatmap_size < 8 or args.sigma <= 0:
        raise MvposeError("options --heatmap-size must be >= 8 and --sigma > 0")
    image_source = args.source in ("blazepose", "network")
    if args.corruption is None:
        args.corruption = "none" if image_source else args.corruption_default
    elif image_source and args.corruption != "none":
        raise MvposeError(f"option --corruption applies to the rendered sources ground_truth/keypoints, got "
                          f"--source {args.source} with --corruption {args.corruption}")
    corruption = Corruption.realistic(args.seed) if args.corruption == "realistic" else Corruption(seed=args.seed)
    threads = torch_threads_from_args(args, apply=False)
    try:
        config = RpsmConfig(bins=args.bins, passes=args.passes, torch_threads=threads)
    except MvposeError as exc:
        raise MvposeError(f"options --bins/--passes: {exc}") from exc
    return EvalOptions(methods=methods, source=args.source, heatmap_size=(args.heatmap_size, args.heatmap_size),
                       sigma=args.sigma, corruption=corruption, config=config)


def stage_from_args(args: argparse.Namespace) -> tuple:
    """(2D stage, its report entry) of an image source; (None, {}) for ground_truth / keypoints."""
    from mvpose_ros.stages.evaluation_stage import build_evaluation_stage

    if args.source != "network" and (args.input_size is not None or args.crop != "ground_truth" or args.box_step):
        raise MvposeError(f"options --input-size, --crop and --box-step apply to --source network only, got --source "
                          f"{args.source}")
    if args.box_step < 0:
        raise MvposeError(f"option --box-step must be >= 0, got {args.box_step}")
    torch_threads_from_args(args)  # the network's forwards (the PSM's sampling has it in its config)
    return build_evaluation_stage(args.source, (args.heatmap_size, args.heatmap_size), args.sigma, args.checkpoint,
                                  args.input_size, args.min_confidence, args.crop, args.fusion, args.box_step)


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
