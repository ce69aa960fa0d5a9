"""Does the people graph with BlazePose (blazepose_multi) lose sets to replay's 2 s in-flight timeout on a busy host?

``mvpose run`` on the real 4-camera clip (``--frames`` frames, config/graph_real_multi.yaml) in fresh processes,
alternating the 2 s timeout (the file plus ``replay_node: in_flight_timeout: 2.0``) with the run's own choice
(the shipped file: ``SLOW_SET_TIMEOUT`` for a pixel-reading 2D source), under ``--busy`` extra spinning processes
on top of the host's load. Per run: frames in, poses out, frames replay counted lost in flight, latency.
Writes bench/results/people_timeout.json (or --output).

    .venv/bin/python bench/bench_people_timeout.py [--frames 20] [--rounds 2] [--busy 2] [--output PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench._common import write_result  # noqa: E402
from bench.bench_torch_threads import start_busy, stop_busy  # noqa: E402

CLIP = REPO.parent / "shared" / "data" / "video" / "pose2sim_single"
CONFIG = REPO / "config" / "graph_real_multi.yaml"
KEYS = ("frames_in", "poses_out", "sets_dropped", "frames_lost_in_flight", "in_flight_timeout_s",
        "latency_ms_median", "latency_ms_p95", "wall_s")


def mvpose(*argv: str) -> str:
    env = dict(os.environ, ROS_DOMAIN_ID=str(170 + os.getpid() % 30))
    done = subprocess.run([sys.executable, "-m", "mvpose_ros.cli", *argv], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=1200, check=True)
    return done.stdout


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--busy", type=int, default=2)
    parser.add_argument("--output", type=Path, default=REPO / "bench" / "results" / "people_timeout.json")
    args = parser.parse_args()
    runs = {"timeout_2s": [], "run_default": []}
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "clip"
        mvpose("convert", "video", "--calibration", str(REPO / "mvpose_ros" / "data" / "rigs" / "pose2sim_single.yaml"),
               "--videos", *[str(CLIP / f"cam0{i}.mp4") for i in range(1, 5)], "--max-frames", str(args.frames),
               "--out", str(bag), "--quiet")
        fast = yaml.safe_load(CONFIG.read_text())
        fast.setdefault("replay_node", {}).setdefault("ros__parameters", {})["in_flight_timeout"] = 2.0
        fast_config = Path(tmp) / "fast.yaml"
        fast_config.write_text(yaml.safe_dump(fast))
        configs = {"timeout_2s": fast_config, "run_default": CONFIG}
        spinners = start_busy(args.busy)
        try:
            for r in range(args.rounds):
                for name in (list(configs) if r % 2 == 0 else list(configs)[::-1]):
                    load = os.getloadavg()[0]
                    out = mvpose("run", "--config", str(configs[name]), "--bag", str(bag), "--json")
                    summary = json.loads(out.strip().splitlines()[-1])
                    runs[name].append({k: summary.get(k) for k in KEYS} | {"load_average_1min_at_start": load})
                    print(name, runs[name][-1], file=sys.stderr)
        finally:
            stop_busy(spinners)
    write_result(args.output, {
        "benchmark": "bench/bench_people_timeout.py",
        "what": f"mvpose run, people graph (config/graph_real_multi.yaml, blazepose_multi), real clip {args.frames} "
                f"frames, {args.busy} extra busy processes; replay's in-flight timeout 2 s vs the run's choice",
        "rounds": args.rounds, "extra_busy_processes": args.busy, "runs": runs,
        "frames_lost_in_flight_total": {k: sum(r["frames_lost_in_flight"] for r in v) for k, v in runs.items()},
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
