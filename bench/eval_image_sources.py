"""Tables 1-3 from a real 2D stage: `mvpose eval`'s figures for every --source on one synthetic bag.

    nice -n 10 .venv/bin/python bench/eval_image_sources.py [--frames 40] [--scale 0.5]

The bag: the shipped S11 walking clip (never trained on by the shipped model) through the real H36M S9
cameras, images rendered at ``--scale`` of 1000 px and stored as JPEG (quality 90, the converters'
default). Sources: ground_truth (clean and realistic corruption), the shipped fusion model on person
crops placed by the ground truth (the paper's H36M protocol) and on whole images (as fusion_node runs
live), and BlazePose when MediaPipe is installed. Each row: MPJPE per method (triangulation, PSM, RPSM),
JDR per joint group, seconds of the 2D stage. Writes ``bench/results/eval_image_sources.json``.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import tempfile
import time
from pathlib import Path

from _common import write_result

from mvpose_ros.core.evaluation.methods import EvalOptions
from mvpose_ros.core.heatmaps.corruption import Corruption
from mvpose_ros.io.bag_evaluation import evaluate_dataset
from mvpose_ros.io.demo_bag import build_demo_bag
from mvpose_ros.stages.evaluation_stage import build_evaluation_stage

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "eval_image_sources.json"


class _Quiet:
    def __call__(self, text: str, force: bool = False) -> None:
        pass

    def done(self) -> None:
        pass


def _tree() -> dict:
    """HEAD and the package files changed in the working tree (other work in progress changes the figures)."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()

    return {"git_head": git("rev-parse", "--short", "HEAD"),
            "package_files_changed_in_tree": git("status", "--short", "mvpose_ros").splitlines()}


def run_source(bag: Path, source: str, corruption: Corruption | None = None, crop: str = "ground_truth") -> dict:
    stage, info = build_evaluation_stage(source, (64, 64), 2.0, crop=crop)
    options = EvalOptions(source=source, corruption=corruption or Corruption())
    start = time.perf_counter()
    try:
        s = evaluate_dataset(bag, "h36m", options, None, _Quiet(), stage=stage, stage_info=info)
    finally:
        if stage is not None:
            stage.close()
    return {"source": source, "options": s["options"], "frames": s["frames"],
            "mpjpe_mm": {m: v["mpjpe_mm"] for m, v in s["methods"].items()},
            "missing_joints": {m: v["missing"] for m, v in s["methods"].items()},
            "jdr_percent": s["jdr_percent"], "passes_mm": s["passes_mm"],
            "seconds_2d_stage": s["heatmap_seconds"], "seconds_total": round(time.perf_counter() - start, 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--scale", type=float, default=0.5)
    args = parser.parse_args()
    rows, tree = {}, _tree()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        build_demo_bag(bag, args.frames, args.scale)
        rows["ground_truth"] = run_source(bag, "ground_truth")
        rows["ground_truth_realistic"] = run_source(bag, "ground_truth", Corruption.realistic(0))
        rows["network_crops"] = run_source(bag, "network")
        rows["network_whole"] = run_source(bag, "network", crop="whole")
        if importlib.util.find_spec("mediapipe") is not None:
            rows["blazepose"] = run_source(bag, "blazepose")
        for name, row in rows.items():
            print(f"{name:24s} MPJPE {row['mpjpe_mm']}  JDR {row['jdr_percent']['Average']}  "
                  f"2D {row['seconds_2d_stage']} s", flush=True)
    write_result(OUT, {"bench": "eval_image_sources", **tree, "frames": args.frames, "image_scale": args.scale,
                       "scene": "shipped S11 walking clip, H36M S9 cameras, JPEG q90 bag (mvpose demo's scene)",
                       "rows": rows})
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
