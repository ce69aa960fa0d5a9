"""The ROS graph on the real pose2sim clip: BlazePose heatmaps -> (epipolar fusion) -> triangulation / RPSM.

    .venv/bin/python bench/bench_real_clip_graph.py [--frames N] [--keep DIR]

Converts the four videos with the shipped ``pose2sim_single`` rig (``mvpose convert video``), runs
``mvpose run --config config/graph_real_video.yaml --record`` once per variant, and scores each
recorded bag with ``mvpose quality`` (reprojection px against BlazePose on the input images, in
frames 30-70 too; bone-length std; leave-one-view-out px; pose rate). Per-stage time: fusion_node's
status (BlazePose source, epipolar fusion, summed per set); the rest of the graph (sync, RPSM,
transport) is the wall time minus those. Compares with the offline figures of
``bench/results/real_clip.json`` (same detector, grids and RPSM settings, no ROS) and the shared
README's plain DLT. Writes bench/results/real_clip_graph.json.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import shutil
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from _common import best_time, write_result  # noqa: E402

from mvpose_ros.cli import main  # noqa: E402

CLIP = ROOT.parent / "shared" / "data" / "video" / "pose2sim_single"
BASE_CONFIG = ROOT / "config" / "graph_real_video.yaml"
#: name -> (fusion_node overrides, rpsm_node overrides) on top of config/graph_real_video.yaml.
VARIANTS = {
    "triangulation": ({}, {"method": "triangulation"}),
    "rpsm": ({}, {}),
    "epipolar_sum+rpsm_coarse": ({"epipolar": "sum", "heatmap_width": 54, "heatmap_height": 96, "sigma": 1.0}, {}),
}
#: The offline counterparts in bench/results/real_clip.json.
OFFLINE = {"triangulation": "dlt", "rpsm": "rpsm", "epipolar_sum+rpsm_coarse": "epipolar_sum+rpsm_coarse"}
FIGURES = ("reprojection_px_median", "reprojection_px_median_30_70", "bone_length_std_mm_median", "loo_px_median",
           "pose_rate", "detection_rate")


def _cli_json(argv: list[str]) -> dict:
    """Run an mvpose subcommand with --json; its JSON object (the last stdout line)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    if code != 0:
        raise SystemExit(f"mvpose {' '.join(argv)} exited {code}")
    return json.loads(out.getvalue().strip().splitlines()[-1])


def _last_fusion_status(record: Path) -> dict:
    from rosbags.rosbag2 import Reader

    from mvpose_ros.io.bag_schema import typestore

    with Reader(record) as reader:
        conn = next(c for c in reader.connections if c.topic == "/heatmaps/status")
        raws = [raw for _, _, raw in reader.messages([conn])]
    return json.loads(typestore().deserialize_cdr(raws[-1], conn.msgtype).data)


def run_variant(name: str, bag: Path, work: Path, cache: Path) -> dict:
    """One graph run + quality scoring of variant ``name``."""
    fusion, rpsm = VARIANTS[name]
    params = yaml.safe_load(BASE_CONFIG.read_text())
    params["fusion_node"]["ros__parameters"].update(fusion | {"status_period": 0.2})
    params["rpsm_node"]["ros__parameters"].update(rpsm)
    config = work / f"{name}.yaml"
    config.write_text(yaml.safe_dump(params))
    record = work / f"{name}_out"
    shutil.rmtree(record, ignore_errors=True)  # a kept folder from an earlier run
    summary = _cli_json(["run", "--config", str(config), "--bag", str(bag), "--record", str(record), "--json"])
    quality = _cli_json(["quality", str(record), "--input", str(bag), "--cache", str(cache), "--json",
                         "--out", str(work / f"{name}_quality")])
    status = _last_fusion_status(record)
    sets = max(1, status["sets_out"])
    fusion_s = sum(status["seconds"].values())
    return {
        "fusion_node": {k: v for k, v in params["fusion_node"]["ros__parameters"].items() if k != "status_period"},
        "rpsm_node": params["rpsm_node"]["ros__parameters"],
        "quality": {k: quality.get(k) for k in FIGURES},
        "graph": {k: summary.get(k) for k in ("frames_in", "poses_out", "sets_dropped", "poses_per_s", "wall_s",
                                               "latency_ms_median", "latency_ms_p95")},
        "stage_seconds_per_set": {"blazepose_source": status["seconds"]["source"] / sets,
                                  "epipolar_fusion": status["seconds"]["epipolar"] / sets,
                                  "rest_sync_rpsm_transport": max(0.0, summary["wall_s"] - fusion_s) / sets},
    }


def fuse_floor_speed(repeats: int = 5) -> dict:
    """EpipolarFuser (maps below FUSE_FLOOR zeroed) against its bare layer, on the epipolar variant's grid.

    Maps: Gaussians (sigma 1 px on 54x96) at a random standing-height skeleton projected into the rig.
    """
    import numpy as np
    import torch

    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.core.heatmaps.grid import heatmap_camera
    from mvpose_ros.core.heatmaps.maps import render_gaussians
    from mvpose_ros.stages.heatmap_sources import EpipolarFuser

    torch.set_num_threads(1)
    grids = [heatmap_camera(c, 54, 96) for c in load_shipped_rig("pose2sim_single")]
    joints = np.array([0.0, 0.0, 1.0]) + np.random.default_rng(0).normal(0.0, 0.3, (17, 3))
    maps = render_gaussians(np.stack([g.project(joints) for g in grids]), 54, 96, 1.0)
    out = {"grid": [54, 96], "sigma_px": 1.0, "torch_threads": 1,
           "input_subnormal_fraction": float(np.mean((maps != 0) & (np.abs(maps) < np.finfo(np.float32).tiny)))}
    for reduce in ("sum", "max"):
        fuser = EpipolarFuser(reduce)
        layer = fuser.layer(grids)
        x = torch.from_numpy(np.ascontiguousarray(maps, dtype=np.float32))[None]

        def bare(layer=layer, x=x):
            with torch.no_grad():
                layer(x)

        bare_s = best_time(bare, repeats)
        floored_s = best_time(lambda fuser=fuser: fuser(maps, grids), repeats)
        out[reduce] = {"bare_s": bare_s, "floored_s": floored_s, "speedup": bare_s / floored_s}
    return out


def main_bench(argv: list[str] | None = None) -> int:
    """Run every variant; write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=100, help="frames of the clip (default 100, all)")
    parser.add_argument("--keep", default=None, help="keep the bags and quality figures in this folder")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated subset of the variants")
    args = parser.parse_args(argv)
    if not CLIP.is_dir():
        raise SystemExit(f"needs the real clip at {CLIP}")
    offline_path = ROOT / "bench" / "results" / "real_clip.json"
    offline = json.loads(offline_path.read_text())["methods"] if offline_path.is_file() else {}
    with tempfile.TemporaryDirectory(prefix="real_clip_graph_") as tmp:
        work = Path(args.keep) if args.keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        bag = work / "clip_bag"
        if not bag.exists():
            main(["convert", "video", "--calibration", str(ROOT / "mvpose_ros" / "data" / "rigs" /
                                                            "pose2sim_single.yaml"),
                  "--videos", *[str(CLIP / f"cam0{i}.mp4") for i in range(1, 5)], "--max-frames", str(args.frames),
                  "--out", str(bag), "--quiet"])
        cache = work / "blazepose_cache.npz"
        results = {}
        for name in args.variants.split(","):
            results[name] = run_variant(name, bag, work, cache)
            results[name]["offline"] = {k: offline.get(OFFLINE[name], {}).get(k) for k in FIGURES}
            print(name, json.dumps(results[name]["quality"]), flush=True)
    write_result(ROOT / "bench" / "results" / "real_clip_graph.json", {
        "name": "real_clip_graph", "clip": "pose2sim_single (4 views, 1080x1920, 60 fps)", "frames": args.frames,
        "rig": "shipped pose2sim_single", "config": "config/graph_real_video.yaml (+ per-variant overrides)",
        "quality_joints": "12 limb joints; reprojection against BlazePose detections (min confidence 0.5)",
        "plain_dlt_shared_readme": {"reprojection_px_median": 17.8, "reprojection_px_frames_30_70": 44.0},
        "offline_source": "bench/results/real_clip.json (same detector, grids, RPSM settings; no ROS)",
        "variants": results, "fuse_floor": fuse_floor_speed(),
    })
    return 0


if __name__ == "__main__":
    sys.exit(main_bench())
