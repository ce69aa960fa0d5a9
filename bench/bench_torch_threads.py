"""Torch's CPU threads for fusion_node's network source on a busy host: thread count and OpenMP wait policy.

One set of the network source (``stages.heatmap_sources.NetworkSource.heatmaps``: the shipped checkpoint,
4 views at 128 px, its learned epipolar-band fusion) is timed in fresh worker processes, one per
configuration: torch's default thread count (the cores) or 1 / 2 threads, with ``OMP_WAIT_POLICY`` unset or
PASSIVE (read by the OpenMP runtime when torch loads, so only a new process can change it). Configurations
alternate within each round, so every one sees the same mix of load; a worker's figure is the median of its
forwards after a warm-up, a configuration's the median over rounds, and the ratios are against the default
(default threads, policy unset) of the same condition. Conditions: the host as it is (other jobs on it) and
the same with ``--busy`` extra spinning processes started by this script (a known contention on top).
Writes bench/results/torch_threads.json (or --output).

    .venv/bin/python bench/bench_torch_threads.py [--rounds 3] [--forwards 6] [--busy 2] [--output PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench._common import write_result  # noqa: E402

CHECKPOINT = REPO / "mvpose_ros" / "data" / "models" / "fusion_small_h36m.pt"
INPUT_SIDE = 128
#: (name, torch threads or None for torch's default, OMP_WAIT_POLICY or None for unset)
CONFIGS = (("default", None, None), ("threads_1", 1, None), ("threads_2", 2, None),
           ("default_passive", None, "PASSIVE"), ("threads_1_passive", 1, "PASSIVE"))


def worker(threads: int | None, forwards: int) -> dict:
    """Time ``forwards`` network sets in this process (after one warm-up); returns the per-set seconds."""
    import numpy as np
    import torch

    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.stages.heatmap_sources import NetworkSource

    if threads is not None:
        torch.set_num_threads(threads)
    source = NetworkSource(str(CHECKPOINT), (INPUT_SIDE, INPUT_SIDE), "learned")
    grids = [source.grid_camera(c) for c in load_shipped_rig("h36m_S9")]
    pixels = np.random.default_rng(0).integers(0, 256, (len(grids), INPUT_SIDE, INPUT_SIDE, 3), dtype=np.uint8)
    source.heatmaps(pixels, grids, None)
    seconds = []
    for _ in range(forwards):
        tic = time.perf_counter()
        source.heatmaps(pixels, grids, None)
        seconds.append(time.perf_counter() - tic)
    return {"threads": torch.get_num_threads(), "seconds": seconds}


def run_worker(threads: int | None, policy: str | None, forwards: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS")}
    if policy is not None:
        env["OMP_WAIT_POLICY"] = policy
    command = [sys.executable, __file__, "--worker", "--forwards", str(forwards)]
    command += ["--threads", str(threads)] if threads is not None else []
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=900, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def start_busy(count: int) -> list[subprocess.Popen]:
    """``count`` processes that spin on a core each (stopped by ``stop_busy``)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]


def stop_busy(processes: list[subprocess.Popen]) -> None:
    for process in processes:
        process.kill()
        process.wait()


def measure(condition: str, busy: int, rounds: int, forwards: int) -> dict:
    """Every configuration ``rounds`` times, alternated (order rotated per round), under ``busy`` spinners."""
    per_config: dict[str, list[float]] = {name: [] for name, _, _ in CONFIGS}
    threads_used: dict[str, int] = {}
    loads = []
    spinners = start_busy(busy)
    try:
        for r in range(rounds):
            order = CONFIGS[r % len(CONFIGS):] + CONFIGS[:r % len(CONFIGS)]
            for name, threads, policy in order:
                loads.append(os.getloadavg()[0])
                result = run_worker(threads, policy, forwards)
                per_config[name].append(statistics.median(result["seconds"]))
                threads_used[name] = result["threads"]
                print(f"{condition} round {r} {name}: {1000 * per_config[name][-1]:.0f} ms", file=sys.stderr)
    finally:
        stop_busy(spinners)
    base = statistics.median(per_config["default"])
    configs = {}
    for name, _threads, policy in CONFIGS:
        median = statistics.median(per_config[name])
        configs[name] = {"torch_threads": threads_used[name], "omp_wait_policy": policy or "unset",
                         "ms_per_set_median": round(1000 * median, 1),
                         "ms_per_set_rounds": [round(1000 * s, 1) for s in per_config[name]],
                         "speedup_vs_default": round(base / median, 3)}
    return {"extra_busy_processes": busy, "load_average_1min_during": [round(x, 2) for x in loads],
            "configs": configs}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--threads", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--forwards", type=int, default=6, help="timed sets per worker (6)")
    parser.add_argument("--rounds", type=int, default=3, help="alternation rounds per condition (3)")
    parser.add_argument("--busy", type=int, default=2, help="spinning processes of the 'busy' condition (2)")
    parser.add_argument("--output", type=Path, default=REPO / "bench" / "results" / "torch_threads.json")
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.threads, args.forwards)))
        return 0
    uptime_before = Path("/proc/loadavg").read_text().split()[:3]
    conditions = {"as_is": measure("as_is", 0, args.rounds, args.forwards),
                  f"plus_{args.busy}_busy": measure("busy", args.busy, args.rounds, args.forwards)}
    write_result(args.output, {
        "benchmark": "bench/bench_torch_threads.py",
        "what": f"one network set (NetworkSource.heatmaps, shipped checkpoint, 4 views x {INPUT_SIDE} px, learned "
                "fusion) per worker process; median of the forwards after a warm-up, median over rounds; "
                "configurations alternated within each round",
        "load_average_before": uptime_before, "load_average_after": Path("/proc/loadavg").read_text().split()[:3],
        "rounds": args.rounds, "forwards_per_worker": args.forwards, "conditions": conditions,
    })
    print(json.dumps({c: {k: v["speedup_vs_default"] for k, v in d["configs"].items()}
                      for c, d in conditions.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
