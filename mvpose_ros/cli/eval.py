"""`mvpose eval`: offline evaluation straight from bags (no DDS), in the layout of the paper's tables.

    mvpose eval --dataset {h36m,totalcapture,generic} BAG_OR_DIR [--method triangulate|psm|rpsm|all]
                [--corruption none|realistic] [--heatmap-size N] [--sigma S] [--passes T] [--bins N]
                [--max-frames N] [--out DIR] [--json] [--quiet]

BAG_OR_DIR is one bag (a rosbag2 folder in the mvpose layout) or a folder searched for bags. The 2D
stage is the graph's: Gaussian heatmaps rendered from each frame's 3D ground truth through the bag's
cameras on a grid covering each image (fusion_node's ``source: ground_truth``), optionally corrupted
like a real detector (``--corruption realistic``: jitter, an occluded joint, a left/right swap and a
spurious peak; seeded by the capture stamp). The 3D stage is rpsm_node's (same core calls).

h36m: MPJPE per action in Table 1's columns (action names from ``/dataset/metadata``); totalcapture:
W2, FS3, A3 for subjects 1-3 and 4-5 (subject/action from the metadata, else the bag name, e.g.
``s4_acting3``); generic: per action label. Every dataset also gets MPJPE after RPSM passes
t = 0, 1, 3, 5, 10 and the 2D stage's JDR per joint group. --out writes report.md, report.json and
PNG plots; --json prints the summary as one JSON object.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from mvpose_ros.errors import MvposeError

__all__ = ["register", "run", "find_bags", "evaluate_bags", "options_from_args", "Progress"]

_METHOD_NAMES = {"triangulate": ("triangulation",), "triangulation": ("triangulation",), "psm": ("psm",),
                 "rpsm": ("rpsm",), "all": ("triangulation", "psm", "rpsm")}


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


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``eval``."""
    parser = subparsers.add_parser("eval", help="evaluate triangulation/PSM/RPSM on dataset bags (paper tables)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bags", metavar="BAG_OR_DIR", help="a bag, or a folder holding bags")
    parser.add_argument("--dataset", choices=["h36m", "totalcapture", "generic"], required=True)
    parser.add_argument("--method", choices=list(_METHOD_NAMES), default="all", help="default all")
    parser.add_argument("--max-frames", type=int, default=None, help="evaluate at most this many frames per bag")
    parser.add_argument("--out", help="report folder (report.md, report.json, PNG plots)")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_evaluation_options(parser, "none")
    parser.set_defaults(func=run)


def find_bags(path: str | Path) -> list[Path]:
    """``path`` if it is a bag (holds metadata.yaml), else every bag below it, sorted; MvposeError if none."""
    root = Path(path)
    if not root.exists():
        raise MvposeError(f"bag or folder '{root}' does not exist")
    if (root / "metadata.yaml").is_file():
        return [root]
    bags = sorted({p.parent for p in root.rglob("metadata.yaml")})
    if not bags:
        raise MvposeError(f"folder '{root}' holds no bag (no metadata.yaml below it)")
    return bags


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


def _keep_frame(frames: Iterator, store: dict, index: int) -> Iterator:
    """Pass frames through; keep the ``index``-th with ground truth (of all bags) in ``store``."""
    for frame in frames:
        if frame.joints_3d is not None:
            if store.get("seen", 0) == index:
                store["frame"], store["index"] = frame, index
            store["seen"] = store.get("seen", 0) + 1
        yield frame


def _with_bag_labels(frames: Iterator, bag: Path) -> Iterator:
    """Frames whose metadata lacks subject/action get the bag's name (e.g. 's1_acting3') there."""
    for frame in frames:
        if not frame.metadata.get("subject") or not frame.metadata.get("action"):
            frame.metadata = {"subject": bag.name, "action": bag.name} | {
                k: v for k, v in frame.metadata.items() if v not in ("", None)}
        yield frame


def evaluate_bags(bags: list[Path], options, priors, max_frames: int | None, progress: Progress,
                  keep: int = 0) -> tuple:
    """Evaluate every bag; returns (merged EvalResult, {'frame', 'index', 'rig'} of the ``keep``-th frame)."""
    from mvpose_ros.core.evaluation.methods import evaluate, merge_results
    from mvpose_ros.io.bag_reader import BagReader

    results, kept, total = [], {}, 0
    for k, bag in enumerate(bags):
        with BagReader(bag) as reader:
            frames = _with_bag_labels(_keep_frame(reader.frames(), kept, keep), bag)
            if max_frames is not None:
                frames = itertools.islice(frames, max(0, max_frames))
            known = reader.num_frames if max_frames is None else min(reader.num_frames, max_frames)

            def report(done: int, k=k, bag=bag, known=known, before=total) -> None:
                progress(f"eval: bag {k + 1}/{len(bags)} {bag.name}: {done}/{known} frames, {before + done} in all")

            try:
                results.append(evaluate(frames, reader.rig, options, priors, progress=report))
            except MvposeError as exc:
                raise MvposeError(f"bag '{bag}': {exc}") from exc
            total += results[-1].num_frames
            if "frame" in kept and "rig" not in kept:
                kept["rig"] = reader.rig
    progress(f"eval: {total} frames from {len(bags)} bag(s)", force=True)
    progress.done()
    return merge_results(results), kept


def report_frame(result, kept: dict, method: str, view: int = 0) -> dict | None:
    """The report's example frame (``evaluate_bags``' kept one): GT, ``method``'s estimate, a view's image."""
    if "frame" not in kept:
        return None
    k = kept["index"]
    return {"gt": result.gt[k], "estimate": result.predictions[method][k], "method": method,
            "title": f"frame {k} (stamp {int(result.stamps_ns[k]) / 1e9:.2f} s), {method}",
            "image": kept["frame"].images[view], "camera": kept["rig"][view]}


def print_table(summary: dict, file=sys.stdout) -> None:
    """The short human table: MPJPE and speed per method."""
    print(f"{'method':<14}{'MPJPE (mm)':>12}{'frames/s':>11}", file=file)
    for method, value in summary["methods"].items():
        err = "-" if value["mpjpe_mm"] is None else f"{value['mpjpe_mm']:.1f}"
        fps = "-" if value["frames_per_second"] is None else f"{value['frames_per_second']:.1f}"
        print(f"{method:<14}{err:>12}{fps:>11}", file=file)


def run(args: argparse.Namespace) -> int:
    """Evaluate, print, write the report."""
    from mvpose_ros.core.evaluation.methods import summary as make_summary
    from mvpose_ros.core.evaluation.report import write_report
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors

    if args.max_frames is not None and args.max_frames < 1:
        raise MvposeError("option --max-frames must be >= 1")
    start = time.perf_counter()
    options = options_from_args(args, _METHOD_NAMES[args.method])
    bags = find_bags(args.bags)
    result, kept = evaluate_bags(bags, options, LimbPriors.default(), args.max_frames, Progress(not args.quiet))
    summary = make_summary(result, args.dataset, options)
    summary["bags"] = [str(b) for b in bags]
    summary["seconds"] = round(time.perf_counter() - start, 3)
    if args.out:
        from mvpose_ros.core.evaluation.metrics import mpjpe

        history = None if result.history is None else np.array([1000 * mpjpe(h, result.gt) for h in result.history])
        method = options.methods[-1]
        paths = write_report(args.out, summary, history, report_frame(result, kept, method),
                             title=f"mvpose eval: {args.dataset}", notes=[f"bags: {', '.join(b.name for b in bags)}"])
        summary["report"] = str(paths[-1])
    if args.json:
        print(json.dumps(summary))
    else:
        print_table(summary)
        if args.out:
            print(f"report: {summary['report']}")
    return 0
