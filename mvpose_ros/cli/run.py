"""`mvpose run`: the whole graph (replay -> sync -> fusion -> rpsm -> eval) in one process on a bag.

mvpose run --config config/graph.yaml --bag BAG [--record OUT_BAG [--record-images]] [--json] [--max-in-flight N]
           [--torch-threads N]

``--record`` keeps every output topic but the images, plus the played bag's latched /rig/calibration
(and /tf_static) and its small 2D/3D ground-truth and metadata topics: ``mvpose quality OUT_BAG`` works on
it alone. ``--record-images`` adds the synchronized images (``/cam_<i>/sync/image_raw[/compressed]``, as
the bag stores them), for BlazePose evidence on real video.

The bag plays as fast as the graph keeps up (at most N frames without a pose back, none dropped for
speed; for a network or BlazePose fusion_node, or a blazepose_multi people_2d_node, replay waits up to 120 s per
set, ``ros.graph.SLOW_SET_TIMEOUT``, unless the file sets replay_node's ``in_flight_timeout``). ``--json`` prints
one JSON object: frames_in, poses_out, sets_dropped, latency_ms_median, latency_ms_p95 (replay's publication of
a frame -> receipt of its /human_pose_3d), poses_per_s, in_flight_timeout_s, and mpjpe_mm when the bag has
/human_pose_3d/ground_truth.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mvpose_ros.cli._options import add_torch_threads_option, torch_threads_from_args
from mvpose_ros.errors import MvposeError

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``run``."""
    parser = subparsers.add_parser("run", help="run the whole ROS graph on a bag in one process",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default=None, help="ROS 2 parameter file (default: built-in defaults)")
    parser.add_argument("--bag", required=True, help="input bag in the mvpose layout")
    parser.add_argument("--record", default=None,
                        help="record the outputs, the rig and the small input topics into this new bag")
    parser.add_argument("--record-images", action="store_true",
                        help="with --record: also record the synchronized camera images (large)")
    parser.add_argument("--max-in-flight", type=int, default=2, help="frames out without a pose back (default 2)")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_torch_threads_option(parser, None, "the parameter file's fusion_node / rpsm_node torch_threads, else 1")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the graph; print the summary. Returns 0."""
    if args.config is not None and not Path(args.config).is_file():
        raise MvposeError(f"--config: '{args.config}' does not exist")
    if args.max_in_flight < 1:
        raise MvposeError(f"--max-in-flight must be >= 1, got {args.max_in_flight}")
    threads = torch_threads_from_args(args, apply=False)
    from mvpose_ros.ros.graph import run_graph

    if args.record_images and args.record is None:
        raise MvposeError("--record-images needs --record OUT_BAG")
    summary = run_graph(args.config, args.bag, args.record, args.max_in_flight, record_images=args.record_images,
                        torch_threads=threads)
    if args.json:
        print(json.dumps(summary))
        return 0
    mpjpe = summary.get("mpjpe_mm")
    print(f"{summary['poses_out']}/{summary['frames_in']} frames -> poses, {summary['sets_dropped']} dropped, "
          f"latency median {summary['latency_ms_median']:.1f} ms, p95 {summary['latency_ms_p95']:.1f} ms, "
          f"{summary['poses_per_s']:.1f} poses/s" + (f", MPJPE {mpjpe:.1f} mm" if mpjpe is not None else ""))
    return 0
