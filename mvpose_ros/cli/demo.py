"""`mvpose demo`: the whole pipeline on shipped data, no dataset and no download.

    mvpose demo [--frames N] [--out DIR] [--json] [--no-graph] [--image-scale S] [--corruption none|realistic]

Builds a 4-camera scene from the shipped motion clip (Human3.6M S11 walking, 500 frames) seen by the
real Human3.6M cameras of subject S9, writes it as a bag (images at ``--image-scale`` of 1000 px), then

- evaluates triangulation, the PSM and the RPSM offline on it (``mvpose eval``'s path) with a
  corrupted 2D stage (jitter, an occluded joint in one view, a left/right swap, a spurious peak:
  ``core.heatmap_corruption``), so the methods differ;
- runs the ROS graph (replay -> sync -> fusion -> rpsm -> eval, ``mvpose run``'s in-process graph) on
  the bag for end-to-end poses per second and latency. fusion_node renders its heatmaps with the
  same corruption when it has the ``corruption`` parameter, else clean (the report says which).

Prints a short table and where the report (markdown + PNG plots) is; ``--json`` prints one JSON object
instead (``mpjpe_mm`` of the default method, rpsm; ``frames``; ``seconds``; per-method figures; graph).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mvpose_ros.cli.eval import Progress, add_evaluation_options, evaluate_bags, options_from_args, report_frame
from mvpose_ros.errors import MvposeError

__all__ = ["register", "run", "build_demo_bag", "run_demo_graph"]

DEFAULT_METHOD = "rpsm"
_RIG = "h36m_S9"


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


def build_demo_bag(path: Path, frames: int, image_scale: float) -> int:
    """Write the demo scene (shipped clip, H36M S9 cameras scaled by ``image_scale``) to bag ``path``."""
    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.io.synthetic import SyntheticScene, load_motion, write_synthetic_bag

    motion = load_motion("builtin")
    rig = load_shipped_rig(_RIG).scaled(image_scale)
    stride = max(1, motion.num_frames // frames)
    scene = SyntheticScene(rig, motion)
    return write_synthetic_bag(path, scene, num_frames=frames, stride=stride,
                               metadata={"subject": "S11", "action": "Walking", "subaction": 1,
                                         "rig": f"{_RIG} x {image_scale}"})


def _fusion_params() -> set[str]:
    from mvpose_ros.ros.graph_params import FUSION_PARAMS

    return {spec.name for spec in FUSION_PARAMS}


def run_demo_graph(bag: Path, folder: Path, options, corruption: str) -> dict:
    """Run ``mvpose run``'s in-process graph on ``bag`` with the demo's 2D/3D settings; its summary dict."""
    import yaml

    from mvpose_ros.ros.graph import run_graph

    fusion = {"heatmap_width": options.heatmap_size[0], "heatmap_height": options.heatmap_size[1],
              "sigma": float(options.sigma)}
    names = _fusion_params()
    corrupted = "corruption" in names
    if corrupted:  # fusion_node renders with core.heatmap_corruption: 'none' | 'realistic', seeded
        fusion["corruption"] = corruption
        if "corruption_seed" in names:
            fusion["corruption_seed"] = int(options.corruption.seed)
    rpsm = {"method": DEFAULT_METHOD, "bins": options.config.bins, "passes": options.config.passes}
    config = folder / "graph_demo.yaml"
    config.write_text(yaml.safe_dump({"fusion_node": {"ros__parameters": fusion},
                                      "rpsm_node": {"ros__parameters": rpsm}}))
    summary = run_graph(config, bag, None, 2)
    summary["corrupted"] = corrupted and corruption != "none"
    return summary


def _table(summary: dict, graph: dict | None, note: str, file=sys.stdout) -> None:
    from mvpose_ros.cli.eval import print_table

    print(note, file=file)
    print_table(summary, file)
    if graph is not None:
        mp = "-" if graph.get("mpjpe_mm") is None else f"{graph['mpjpe_mm']:.1f}"
        print(f"graph ({graph['method']}, {'corrupted' if graph['corrupted'] else 'clean'} heatmaps): "
              f"{graph['poses_out']}/{graph['frames_in']} poses, MPJPE {mp} mm, {graph['poses_per_s']:.1f} poses/s, "
              f"latency median {graph['latency_ms_median']:.0f} ms, p95 {graph['latency_ms_p95']:.0f} ms", file=file)


def _graph_json(graph: dict | None) -> dict | None:
    if graph is None:
        return None
    keys = ("frames_in", "poses_out", "sets_dropped", "latency_ms_median", "latency_ms_p95", "poses_per_s", "wall_s",
            "mpjpe_mm", "method", "corrupted")
    return {k: graph.get(k) for k in keys}


def run(args: argparse.Namespace) -> int:
    """Build the bag, evaluate, run the graph, write the report, print."""
    from mvpose_ros.core.evaluation.methods import summary as make_summary
    from mvpose_ros.core.evaluation.metrics import mpjpe
    from mvpose_ros.core.evaluation.report import write_report
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors

    if not 2 <= args.frames <= 500:
        raise MvposeError(f"option --frames must be in [2, 500], got {args.frames}")
    if not 0.05 <= args.image_scale <= 1.0:
        raise MvposeError(f"option --image-scale must be in [0.05, 1], got {args.image_scale}")
    start = time.perf_counter()
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MvposeError(f"option --out: cannot create '{out}' ({exc})") from exc
    options = options_from_args(args, ("triangulation", "psm", "rpsm"))
    progress = Progress(not args.quiet and not args.json)
    with tempfile.TemporaryDirectory(prefix="mvpose_demo_") as tmp:
        bag = Path(tmp) / "demo_bag"
        progress(f"demo: writing {args.frames} frames of 4 views to a bag ...", force=True)
        build_seconds = time.perf_counter()
        build_demo_bag(bag, args.frames, args.image_scale)
        build_seconds = time.perf_counter() - build_seconds
        result, kept = evaluate_bags([bag], options, LimbPriors.default(), None, progress, keep=args.frames // 2)
        graph = None
        if not args.no_graph:
            progress("demo: running the ROS graph (replay -> sync -> fusion -> rpsm -> eval) ...", force=True)
            graph = run_demo_graph(bag, Path(tmp), options, args.corruption)
        summary = make_summary(result, "h36m", options)
        history = np.array([1000 * mpjpe(h, result.gt) for h in result.history])
        frame_info = report_frame(result, kept, DEFAULT_METHOD, view=1)
    if graph is None:
        path_note = "3D methods: offline evaluation path (graph run skipped with --no-graph)"
    elif graph["corrupted"]:
        path_note = "3D methods: offline path; graph run with the same corrupted heatmaps"
    else:
        path_note = ("3D methods under corruption: offline path (same core calls as the graph); the graph run used "
                     "clean heatmaps: fusion_node has no 'corruption' parameter yet")
    notes = [f"scene: shipped clip (H36M S11 walking) through the real H36M {_RIG} cameras, "
             f"images x{args.image_scale}, bag written in {build_seconds:.1f} s", path_note]
    if graph is not None:
        g = _graph_json(graph)
        notes.append("graph: " + ", ".join(f"{k} {v:.1f}" if isinstance(v, float) else f"{k} {v}"
                                           for k, v in g.items()))
    paths = write_report(out, summary | {"graph": _graph_json(graph)}, history, frame_info,
                         title="mvpose demo", notes=notes)
    seconds = time.perf_counter() - start
    report = {"mpjpe_mm": summary["methods"][DEFAULT_METHOD]["mpjpe_mm"], "method": DEFAULT_METHOD,
              "frames": summary["frames"], "seconds": round(seconds, 2),
              "methods": {m: {"mpjpe_mm": v["mpjpe_mm"], "frames_per_second": v["frames_per_second"]}
                          for m, v in summary["methods"].items()},
              "passes_mm": summary["passes_mm"], "jdr_average_percent": summary["jdr_percent"].get("Average"),
              "corruption": args.corruption, "graph": _graph_json(graph), "report": str(paths[-1]),
              "files": [str(p) for p in paths]}
    if args.json:
        print(json.dumps(report))
        return 0
    _table(summary, graph, f"mvpose demo: {summary['frames']} frames, 4 cameras ({_RIG}), 2D stage: ground-truth "
                           f"heatmaps, corruption {args.corruption}")
    print(f"done in {seconds:.1f} s; report: {paths[-1]}")
    return 0

