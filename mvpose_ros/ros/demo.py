"""``mvpose demo``'s pipeline: write the demo bag, evaluate it offline, run the in-process graph on it, report.

Lives beside ``ros.graph`` because it runs the graph; the bag and the offline evaluation come from io.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from mvpose_ros.io.demo_bag import DEMO_RIG, build_demo_bag

__all__ = ["DEFAULT_METHOD", "run_demo", "run_demo_graph", "graph_json"]

DEFAULT_METHOD = "rpsm"
_GRAPH_KEYS = ("frames_in", "poses_out", "sets_dropped", "latency_ms_median", "latency_ms_p95", "poses_per_s",
               "wall_s", "mpjpe_mm", "method", "corrupted", "source")


def _fusion_params() -> set[str]:
    from mvpose_ros.ros.graph_params import FUSION_PARAMS

    return {spec.name for spec in FUSION_PARAMS}


def run_demo_graph(bag: Path, folder: Path, options, corruption: str, stage_info: dict | None = None) -> dict:
    """Run ``mvpose run``'s in-process graph on ``bag`` with the demo's 2D/3D settings; its summary dict.

    An image source runs in fusion_node as it would live: BlazePose, or the network with ``stage_info``'s
    checkpoint and input size on whole images (fusion_node's default ``crop``; it also has detector / tracked
    person crops). ``run_graph`` waits ``SLOW_SET_TIMEOUT`` for each pose of such a source.
    """
    import yaml

    from mvpose_ros.ros.graph import run_graph

    fusion = {"heatmap_width": options.heatmap_size[0], "heatmap_height": options.heatmap_size[1],
              "sigma": float(options.sigma)}
    names = _fusion_params()
    corrupted = "corruption" in names
    if options.source in ("blazepose", "network"):
        fusion["source"] = options.source
        if options.source == "network":
            side = (stage_info or {}).get("input_size", [256, 256])
            fusion.update(checkpoint=str(stage_info["checkpoint"]), input_width=int(side[0]),
                          input_height=int(side[1]))
        corrupted = False
    if corrupted:  # fusion_node renders with core.heatmaps.corruption: 'none' | 'realistic', seeded
        fusion["corruption"] = corruption
        if "corruption_seed" in names:
            fusion["corruption_seed"] = int(options.corruption.seed)
    rpsm = {"method": DEFAULT_METHOD, "bins": options.config.bins, "passes": options.config.passes}
    if options.config.torch_threads is not None and "torch_threads" in names:  # --torch-threads reaches the graph
        fusion["torch_threads"] = rpsm["torch_threads"] = int(options.config.torch_threads)
    config = folder / "graph_demo.yaml"
    sections = {"fusion_node": {"ros__parameters": fusion}, "rpsm_node": {"ros__parameters": rpsm}}
    config.write_text(yaml.safe_dump(sections))
    summary = run_graph(config, bag, None, 2)
    summary["corrupted"] = corrupted and corruption != "none"
    summary["source"] = fusion.get("source", "ground_truth")
    return summary


def graph_json(graph: dict | None) -> dict | None:
    """The graph run's figures the demo reports (None: no graph run)."""
    if graph is None:
        return None
    return {k: graph.get(k) for k in _GRAPH_KEYS}


def _path_note(graph: dict | None, options) -> str:
    if options.source in ("blazepose", "network"):
        live = "" if graph is None else f"; graph run with fusion_node's {graph['source']} source"
        return f"2D stage: {options.source} on the bag's rendered images (offline path){live}"
    if graph is None:
        return "3D methods: offline evaluation path (graph run skipped with --no-graph)"
    if graph["corrupted"]:
        return "3D methods: offline path; graph run with the same corrupted heatmaps"
    return ("3D methods under corruption: offline path (same core calls as the graph); the graph run used "
            "clean heatmaps: fusion_node has no 'corruption' parameter yet")


def run_demo(out: Path, frames: int, image_scale: float, options, corruption: str, with_graph: bool,
             progress, stage=None, stage_info: dict | None = None) -> dict:
    """Build the bag, evaluate it, run the graph (``with_graph``), write the report into ``out``.

    Returns the demo's JSON object: mpjpe_mm (of DEFAULT_METHOD), method, frames, seconds, methods, passes_mm,
    jdr_average_percent, corruption, source, graph, report, files. ``progress`` is the CLI's progress line;
    ``stage`` / ``stage_info``: the 2D stage of an image source and its report entry
    (``stages.evaluation_stage.build_evaluation_stage``).
    """
    from mvpose_ros.core.evaluation.methods import summary as make_summary
    from mvpose_ros.core.evaluation.metrics import mpjpe
    from mvpose_ros.core.evaluation.report import write_report
    from mvpose_ros.core.pose3d.limb_priors import LimbPriors
    from mvpose_ros.io.bag_evaluation import evaluate_bags, report_frame

    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mvpose_demo_") as tmp:
        bag = Path(tmp) / "demo_bag"
        progress(f"demo: writing {frames} frames of 4 views to a bag ...", force=True)
        build_seconds = time.perf_counter()
        build_demo_bag(bag, frames, image_scale)
        build_seconds = time.perf_counter() - build_seconds
        result, kept = evaluate_bags([bag], options, LimbPriors.default(), None, progress, keep=frames // 2,
                                     stage=stage)
        graph = None
        if with_graph:
            progress("demo: running the ROS graph (replay -> sync -> fusion -> rpsm -> eval) ...", force=True)
            graph = run_demo_graph(bag, Path(tmp), options, corruption, stage_info)
        summary = make_summary(result, "h36m", options)
        summary["options"].update(stage_info or {})
        history = np.array([1000 * mpjpe(h, result.gt) for h in result.history])
        frame_info = report_frame(result, kept, DEFAULT_METHOD, view=1)
    notes = [f"scene: shipped clip (H36M S11 walking) through the real H36M {DEMO_RIG} cameras, "
             f"images x{image_scale}, bag written in {build_seconds:.1f} s", _path_note(graph, options)]
    if graph is not None:
        notes.append("graph: " + ", ".join(f"{k} {v:.1f}" if isinstance(v, float) else f"{k} {v}"
                                           for k, v in graph_json(graph).items()))
    paths = write_report(out, summary | {"graph": graph_json(graph)}, history, frame_info,
                         title="mvpose demo", notes=notes)
    seconds = time.perf_counter() - start
    return {"mpjpe_mm": summary["methods"][DEFAULT_METHOD]["mpjpe_mm"], "method": DEFAULT_METHOD,
            "frames": summary["frames"], "seconds": round(seconds, 2),
            "methods": {m: {"mpjpe_mm": v["mpjpe_mm"], "frames_per_second": v["frames_per_second"]}
                        for m, v in summary["methods"].items()},
            "passes_mm": summary["passes_mm"], "jdr_average_percent": summary["jdr_percent"].get("Average"),
            "corruption": corruption, "source": options.source, "source_options": dict(stage_info or {}),
            "graph": graph_json(graph), "report": str(paths[-1]),
            "files": [str(p) for p in paths]}
