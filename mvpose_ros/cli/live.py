"""`mvpose live`: live cameras (or video files at their rate) through the whole graph in one process.

mvpose live --rig RIG --cameras SRC [SRC ...] [--config config/graph_live.yaml] [--rig-cameras NAME ...]
            [--duration S] [--record OUT_BAG] [--json] [--torch-threads N]

Each SRC is a V4L2 device (/dev/video0), an RTSP/HTTP stream (rtsp://..., http://...) or a video file
(played at its own frame rate, stopped at its end); the i-th is camera cam_<i> and stands for the i-th
camera of the rig file (or the one --rig-cameras names). Runs until --duration s, Ctrl-C, or the end of
every video file; ``--json`` prints one JSON object: per camera its frames, reconnects, stalls and
refused frames, poses_out, poses_per_s, latency_ms_median / p95 (capture stamp -> 3D pose received).
The default --config is the shipped config/graph_live.yaml (BlazePose as the 2D stage).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mvpose_ros.cli._options import add_torch_threads_option, torch_threads_from_args
from mvpose_ros.errors import MvposeError

__all__ = ["register", "run"]

#: The shipped parameter file of a live session (source tree or installed share/).
DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "config" / "graph_live.yaml"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``live``."""
    parser = subparsers.add_parser("live", help="run live cameras (or video files) through the graph in one process",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rig", required=True, help="rig file (any supported calibration format) or shipped rig name")
    parser.add_argument("--cameras", nargs="+", required=True, metavar="SRC",
                        help="camera sources in rig order: /dev/videoN, rtsp:// or http:// URLs, or video files")
    parser.add_argument("--rig-cameras", nargs="+", default=(), metavar="NAME",
                        help="the rig camera of each source, by name (default: the i-th rig camera)")
    parser.add_argument("--config", default=None,
                        help="ROS 2 parameter file (default: config/graph_live.yaml, BlazePose 2D stage)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--record", default=None, help="record the cameras, rig and every output into this new bag")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_torch_threads_option(parser, None, "the parameter file's fusion_node / rpsm_node torch_threads, else 1")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the session; print the summary. Returns 0."""
    config = Path(args.config) if args.config is not None else DEFAULT_CONFIG
    if not config.is_file():
        raise MvposeError(f"--config: '{config}' does not exist")
    if args.duration is not None and not args.duration > 0:
        raise MvposeError(f"--duration must be > 0 s, got {args.duration}")
    threads = torch_threads_from_args(args, apply=False)
    from mvpose_ros.ros.live import run_live
    from mvpose_ros.ros.qos import use_shm_profile

    use_shm_profile()
    summary = run_live(config, args.rig, args.cameras, args.rig_cameras, args.duration, args.record,
                       torch_threads=threads)
    if args.json:
        print(json.dumps(summary))
        return 0
    for cam, status in summary["cameras"].items():
        print(f"{cam}: {status['source']}: {status['published']} frames published, {status['reconnects']} "
              f"reconnects, {status['stalls']} stalls, {status['dropped']['refused_size']} refused")
    latency = summary["latency_ms_median"]
    print(f"{summary['poses_out']} poses in {summary['wall_s']:.1f} s ({summary['poses_per_s']:.2f} poses/s)"
          + (f", capture -> pose latency median {latency:.0f} ms, p95 {summary['latency_ms_p95']:.0f} ms"
             if latency is not None else ""))
    return 0
