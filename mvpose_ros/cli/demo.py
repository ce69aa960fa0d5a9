"""`mvpose demo`: the whole pipeline on shipped data, no dataset and no download.

    mvpose demo [--frames N] [--out DIR] [--json] [--no-graph] [--image-scale S] [--corruption none|realistic]
                [--source ground_truth|keypoints|blazepose|network] [--checkpoint PT] [--crop ground_truth|whole]

Builds a 4-camera scene from the shipped motion clip (Human3.6M S11 walking, 500 frames) seen by the
real Human3.6M cameras of subject S9, writes it as a bag (images at ``--image-scale`` of 1000 px), then

- evaluates triangulation, the PSM and the RPSM offline on it (``mvpose eval``'s path) with a
  corrupted 2D stage (jitter, an occluded joint in one view, a left/right swap, a spurious peak:
  ``core.heatmaps.corruption``), so the methods differ;
- runs the ROS graph (replay -> sync -> fusion -> rpsm -> eval, ``mvpose run``'s in-process graph) on
  the bag for end-to-end poses per second and latency. fusion_node renders its heatmaps with the
  same corruption when it has the ``corruption`` parameter, else clean (the report says which).

``--source network`` runs the shipped fusion model (``mvpose_ros/data/models/fusion_small_h36m.pt``, or
``--checkpoint``) on the bag's rendered images instead, on person crops placed by the ground truth
(``--crop whole``: whole images, as fusion_node does live; the graph run always does that);
``--source blazepose`` runs MediaPipe BlazePose (installed with the ``blazepose`` extra).

Prints a short table and where the report (markdown + PNG plots) is; ``--json`` prints one JSON object
instead (``mpjpe_mm`` of the default method, rpsm; ``frames``; ``seconds``; per-method figures; graph).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mvpose_ros.cli._options import Progress, add_evaluation_options, options_from_args, print_table, stage_from_args
from mvpose_ros.errors import MvposeError

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``demo``."""
    parser = subparsers.add_parser("demo", help="end-to-end demo on the shipped motion clip (no dataset needed)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=100, help="frames taken evenly from the clip (default 100)")
    parser.add_argument("--out", default="mvpose_demo", help="report folder (default ./mvpose_demo)")
    parser.add_argument("--image-scale", type=float, default=0.2, help="image scale of the bag (default 0.2)")
    parser.add_argument("--no-graph", action="store_true", help="skip the ROS graph run (offline evaluation only)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_evaluation_options(parser, "realistic")
    parser.set_defaults(func=run)


def _ms(value: float | None) -> str:
    """Milliseconds for the table; '-' when the graph returned no pose to time."""
    return "-" if value is None else f"{value:.0f}"


def _table(report: dict, note: str, file=sys.stdout) -> None:
    print(note, file=file)
    print_table(report, file)
    graph = report["graph"]
    if graph is not None:
        mp = "-" if graph.get("mpjpe_mm") is None else f"{graph['mpjpe_mm']:.1f}"
        heatmaps = graph.get("source") or "ground_truth"
        if heatmaps == "ground_truth":
            heatmaps = f"{'corrupted' if graph['corrupted'] else 'clean'} ground-truth"
        print(f"graph ({graph['method']}, {heatmaps} heatmaps): "
              f"{graph['poses_out']}/{graph['frames_in']} poses, MPJPE {mp} mm, {graph['poses_per_s']:.1f} poses/s, "
              f"latency median {_ms(graph['latency_ms_median'])} ms, p95 {_ms(graph['latency_ms_p95'])} ms", file=file)


def run(args: argparse.Namespace) -> int:
    """Check the options, run the demo, print."""
    from mvpose_ros.io.demo_bag import DEMO_RIG
    from mvpose_ros.ros.demo import run_demo

    if not 2 <= args.frames <= 500:
        raise MvposeError(f"option --frames must be in [2, 500], got {args.frames}")
    if not 0.05 <= args.image_scale <= 1.0:
        raise MvposeError(f"option --image-scale must be in [0.05, 1], got {args.image_scale}")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MvposeError(f"option --out: cannot create '{out}' ({exc})") from exc
    options = options_from_args(args, ("triangulation", "psm", "rpsm"))
    progress = Progress(not args.quiet and not args.json)
    stage, stage_info = stage_from_args(args)
    try:
        report = run_demo(out, args.frames, args.image_scale, options, args.corruption, not args.no_graph, progress,
                          stage, stage_info)
    finally:
        if stage is not None:
            stage.close()
    if args.json:
        print(json.dumps(report))
        return 0
    two_d = {"ground_truth": f"ground-truth heatmaps, corruption {args.corruption}",
             "keypoints": f"heatmaps at the 2D keypoints, corruption {args.corruption}",
             "blazepose": "BlazePose on the rendered images",
             "network": f"fusion network {Path(stage_info.get('checkpoint', '')).name} on the rendered images "
                        f"({stage_info.get('crop')} crops)"}[args.source]
    _table(report, f"mvpose demo: {report['frames']} frames, 4 cameras ({DEMO_RIG}), 2D stage: {two_d}")
    print(f"done in {report['seconds']:.1f} s; report: {report['report']}")
    return 0
