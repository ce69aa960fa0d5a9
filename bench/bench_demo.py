"""`mvpose demo` end to end: wall time of the command, the methods' MPJPE, graph speed and latency.

Runs ``python -m mvpose_ros.cli demo --json`` (default 100 frames, realistic 2D corruption) as a fresh
process, so imports and the bag build count, then once with ``--corruption none``, where the graph and
the offline path see the same heatmaps and must give the same RPSM MPJPE. Speed ratio: the graph's
poses per second over the offline RPSM's frames per second (the baseline, same run).

Run: ``.venv/bin/python bench/bench_demo.py`` (about a minute). Writes ``bench/results/demo.json``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import write_result

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "demo.json"


def run_demo(out: Path, *extra: str) -> dict:
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", "demo", "--json", "--out", str(out), *extra],
                          capture_output=True, text=True, cwd=ROOT, check=True)
    report = json.loads(proc.stdout)
    report["command_wall_s"] = round(time.perf_counter() - start, 2)
    graph = report.get("graph") or {}
    rpsm_fps = report["methods"]["rpsm"]["frames_per_second"]
    if graph.get("poses_per_s") and rpsm_fps:
        report["graph_over_offline_rpsm_speed"] = round(graph["poses_per_s"] / rpsm_fps, 3)
    report.pop("files", None)
    return report


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        realistic = run_demo(Path(tmp) / "realistic")
        clean = run_demo(Path(tmp) / "clean", "--corruption", "none")
    write_result(OUT, {"benchmark": "mvpose demo (python -m mvpose_ros.cli demo --json)",
                       "realistic_corruption": realistic, "no_corruption": clean})
    print(json.dumps({"realistic": realistic["methods"], "wall_s": realistic["command_wall_s"],
                      "graph": realistic["graph"], "clean_graph_mpjpe": (clean["graph"] or {}).get("mpjpe_mm"),
                      "clean_offline_rpsm": clean["mpjpe_mm"]}, indent=1))


if __name__ == "__main__":
    main()
