"""Node start-up time before / after a change: process start -> node constructed, in fresh processes.

Each sample is one worker process that imports a node module, initializes rclpy (its own domain id) and
constructs the node as ``mvpose run`` does (parameter overrides), then reports; the time is taken in this
process from the spawn to that report. The two trees are a ``git archive`` of ``--before`` (a commit) and
the working tree; samples alternate before / after per node and repeat, and the figure per node and tree is
the median, after one untimed round that writes each tree's bytecode and numba kernel cache. The worker
also reports which heavy modules (torch, cv2, numba, LiteRT, MediaPipe) the start loaded.
Writes bench/results/node_start.json (or --output).

    .venv/bin/python bench/bench_node_start.py --before COMMIT [--repeats 3] [--nodes LABEL ...] [--output PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench._common import write_result  # noqa: E402

#: (label, node module, class, parameter overrides; "{bag}" is replaced by a small synthetic bag)
NODES = (
    ("replay_node", "replay_node", "ReplayNode", {"bag": "{bag}"}),
    ("sync_node", "sync_node", "SyncNode", {}),
    ("rpsm_node (triangulation)", "rpsm_node", "RpsmNode", {"method": "triangulation"}),
    ("rpsm_node (rpsm)", "rpsm_node", "RpsmNode", {"method": "rpsm"}),
    ("eval_node", "eval_node", "EvalNode", {}),
    ("fusion_node (ground_truth)", "fusion_node", "FusionNode", {"source": "ground_truth"}),
)
HEAVY = ("torch", "cv2", "numba", "ai_edge_litert", "mediapipe")

_WORKER = """
import importlib, json, sys
HEAVY = tuple(sys.argv[5].split(","))
import rclpy
from rclpy.parameter import Parameter
module = importlib.import_module("mvpose_ros.ros.nodes." + sys.argv[1])
params = json.loads(sys.argv[3])
context = rclpy.Context()
rclpy.init(context=context, domain_id=int(sys.argv[4]))
overrides = [Parameter(k, value=v) for k, v in params.items()]
node = getattr(module, sys.argv[2])(context=context, parameter_overrides=overrides)
print(json.dumps({"heavy": sorted(m for m in HEAVY if m in sys.modules)}), flush=True)
node.destroy_node()
rclpy.shutdown(context=context)
"""


def write_bag(path: Path) -> None:
    """Three frames of the synthetic H36M scene (the replay node opens it and reads its topics)."""
    from mvpose_ros.io.synthetic import SyntheticScene, load_motion, resolve_rig, write_synthetic_bag

    scene = SyntheticScene(resolve_rig("h36m:S9").scaled(0.25), load_motion())
    write_synthetic_bag(path, scene, num_frames=3, stride=5, image_format="jpeg")


def start_once(tree: Path, module: str, cls: str, params: dict, domain: int) -> tuple[float, list[str]]:
    """Seconds from spawn to the constructed node, and the heavy modules loaded, for one worker in ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    tic = time.perf_counter()
    process = subprocess.Popen([sys.executable, "-c", _WORKER, module, cls, json.dumps(params), str(domain),
                                ",".join(HEAVY)],
                               cwd=tree, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = process.stdout.readline()
    seconds = time.perf_counter() - tic
    _, err = process.communicate(timeout=300)
    if not line:
        raise RuntimeError(f"{module} in {tree} did not start: {err[-2000:]}")
    return seconds, json.loads(line)["heavy"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", required=True, help="commit of the 'before' tree")
    parser.add_argument("--repeats", type=int, default=3, help="samples per node and tree (3)")
    parser.add_argument("--nodes", nargs="+", default=None, help="labels of the nodes to start (default: all)")
    parser.add_argument("--output", type=Path, default=REPO / "bench" / "results" / "node_start.json")
    args = parser.parse_args()
    chosen = [n for n in NODES if args.nodes is None or n[0] in args.nodes]
    before_commit = subprocess.run(["git", "rev-parse", "--short", args.before], cwd=REPO, capture_output=True,
                                   text=True, check=True).stdout.strip()
    after_commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True,
                                  text=True, check=True).stdout.strip()
    loads = [Path("/proc/loadavg").read_text().split()[:3]]
    with tempfile.TemporaryDirectory() as tmp:
        before = Path(tmp) / "before"
        before.mkdir()
        archive = subprocess.run(["git", "archive", args.before, "mvpose_ros"], cwd=REPO, capture_output=True,
                                 check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(before)], input=archive, check=True)
        bag = Path(tmp) / "bag"
        write_bag(bag)
        trees = {"before": before, "after": REPO}
        samples = {label: {t: [] for t in trees} for label, *_ in chosen}
        heavy = {label: {} for label, *_ in chosen}
        domain = 150 + os.getpid() % 50
        for r in range(-1, args.repeats):  # round -1 warms both trees (bytecode, numba's kernel cache), untimed
            for label, module, cls, params in chosen:
                params = {k: (v.format(bag=bag) if isinstance(v, str) else v) for k, v in params.items()}
                order = list(trees) if r % 2 == 0 else list(trees)[::-1]
                for tree_name in order:
                    seconds, loaded = start_once(trees[tree_name], module, cls, params, domain)
                    if r < 0:
                        continue
                    samples[label][tree_name].append(seconds)
                    heavy[label][tree_name] = loaded
                    print(f"round {r} {label} {tree_name}: {seconds:.2f} s {loaded}", file=sys.stderr)
            loads.append(Path("/proc/loadavg").read_text().split()[:3])
    nodes = {}
    for label, *_ in chosen:
        b, a = (statistics.median(samples[label][t]) for t in ("before", "after"))
        nodes[label] = {"before_s_median": round(b, 2), "after_s_median": round(a, 2), "ratio_before_over_after":
                        round(b / a, 2), "before_s": [round(x, 2) for x in samples[label]["before"]],
                        "after_s": [round(x, 2) for x in samples[label]["after"]],
                        "heavy_modules_loaded": heavy[label]}
    write_result(args.output, {
        "benchmark": "bench/bench_node_start.py",
        "what": "process spawn -> node constructed (imports, rclpy init, parameters, the node's own start-up "
                "work such as rpsm_node's numba kernels), one fresh process per sample, before/after alternated",
        "before_commit": before_commit, "after_commit": after_commit, "repeats": args.repeats,
        "load_average_per_round": loads, "nodes": nodes,
    })
    print(json.dumps({k: [v["before_s_median"], v["after_s_median"]] for k, v in nodes.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
