"""rpsm_node's start with a cold and a warm numba cache, over real DDS: first answered set and the switch's pause.

Each round starts rpsm_node (graph.yaml, h36m_S9 rig, method rpsm) as its own process with ``NUMBA_CACHE_DIR``
an empty folder (cold: a child process compiles the kernels while the numpy path serves,
``core.pose3d.kernel_warmup``), then again with the folder that run filled (warm: the kernels load before the
node subscribes). From the spawn on, this process publishes ground-truth heatmap sets of the shipped motion
through the real H36M S9 rig at ``--rate`` Hz (as a camera does: the sets before the node subscribes are lost)
until ``--after`` s after the kernels serve. Per run: seconds from the spawn to the first answered set, to the
kernels serving; the node's own blocking pause at the switch (``switch_s``: the cache load in its executor
thread) and the longest gap between answered sets seen here; sets sent after the first answer and those
answered; numba's cache hits / misses in the node. Writes bench/results/rpsm_cold_start.json (or --output).

With ``--before COMMIT`` each round first starts that commit's rpsm_node with an empty cache of its own (it
compiled before subscribing): the baseline, in the same run.

    .venv/bin/python bench/bench_rpsm_cold_start.py [--rounds 2] [--rate 25] [--after 4] [--before COMMIT]
        [--output PATH]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "test"))  # the DDS harness the node tests use

from bench._common import write_result  # noqa: E402
from mvpose_ros.ros.qos import use_shm_profile  # noqa: E402

use_shm_profile()  # this process's participants use the graph's transports (before any context exists)

from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from ros_harness import RosDomain, start_node, stop  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402

CAMS = ["cam_0", "cam_1", "cam_2", "cam_3"]


def _sets(count: int):
    """(maps per view, grids) of ``count`` frames of the shipped motion, rendered once."""
    from mvpose_ros.core.calibration import load_shipped_rig
    from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth
    from mvpose_ros.io.synthetic import load_motion

    rig = load_shipped_rig("h36m_S9")
    grids = [heatmap_camera(c, 64, 48) for c in rig]
    motion = load_motion()
    return [render_ground_truth(motion.joints[(5 * k) % len(motion.joints)], grids, 2.0) for k in range(count)], grids


def run_once(cache: Path, sets, grids, rate: float, after: float, limit: float, folder: Path,
             tree: Path = REPO) -> dict:
    """One node start with ``NUMBA_CACHE_DIR=cache`` from the source ``tree``; the figures of the module docstring."""
    from mvpose_ros.ros.convert import camera_to_camera_info
    from mvpose_ros.ros.heatmap_msgs import heatmaps_to_image
    from mvpose_ros.ros.sync import ns_to_stamp, stamp_ns

    ros = RosDomain("rpsm_cold_start")
    node = ros.node
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)  # the graph's output_qos depth
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    answered: dict[int, float] = {}
    status: list[dict] = []
    node.create_subscription(PoseArray, "/human_pose_3d",
                             lambda m: answered.setdefault(stamp_ns(m), time.perf_counter()), qos)
    node.create_subscription(String, "/human_pose_3d/status", lambda m: status.append(json.loads(m.data)), latched)
    pubs = {c: (node.create_publisher(Image, f"/{c}/heatmaps", qos),
                node.create_publisher(CameraInfo, f"/{c}/heatmaps/camera_info", qos)) for c in CAMS}
    env = dict(ros.env, NUMBA_CACHE_DIR=str(cache))
    params = ["--params-file", str(REPO / "config" / "graph.yaml"), "-p", "rig_file:=h36m_S9",
              "-p", "status_period:=0.1"]
    log = folder / f"rpsm_{time.monotonic_ns()}.log"
    spawn = time.perf_counter()
    if tree == REPO:
        proc = start_node("rpsm_node", params, env, log)
    else:  # another commit's tree: its package first on sys.path (python -m puts the cwd there)
        proc = subprocess.Popen([sys.executable, "-m", "mvpose_ros.ros.nodes.rpsm_node", "--ros-args", *params],
                                env=env, stdout=open(log, "w+"), stderr=subprocess.STDOUT, cwd=tree)
    sent: dict[int, float] = {}
    served_at = None
    try:
        k, next_send = 0, spawn
        while time.perf_counter() - spawn < limit and proc.poll() is None:
            now = time.perf_counter()
            if now >= next_send:
                stamp_value = 10**9 + k * 10**7
                stamp = ns_to_stamp(stamp_value)
                maps = sets[k % len(sets)]
                for v, cam in enumerate(CAMS):
                    pubs[cam][0].publish(heatmaps_to_image(maps[v], grids[v].frame_id, stamp))
                    pubs[cam][1].publish(camera_to_camera_info(grids[v], stamp))
                sent[stamp_value] = now
                k, next_send = k + 1, next_send + 1.0 / rate
            ros.executor.spin_once(timeout_sec=0.002)
            if served_at is None and status and status[-1].get("kernels", {"state": "compiled"})["state"] in (
                    "compiled", "failed"):  # a tree without the warm-up serves the kernels from its first status
                served_at = time.perf_counter()
            if served_at is not None and time.perf_counter() - served_at > after:
                break
        ros.spin_for(1.0)  # answers and a status still on their way
    finally:
        stop(proc)
        ros.close()
    times = sorted(answered.values())
    first = times[0] if times else None
    gaps = [b - a for a, b in zip(times, times[1:])]
    after_first = [s for s, t in sent.items() if first is not None and t >= first]
    kernels = status[-1].get("kernels", {}) if status else {}
    lost = [t for s, t in sent.items() if first is not None and t >= first and s not in answered]
    switch = served_at if kernels.get("switch_s") is not None else None
    return {"first_answer_s": None if first is None else round(first - spawn, 3),
            "kernels_serving_s": None if served_at is None else round(served_at - spawn, 3),
            "node_ready_after_start_s": kernels.get("ready_after_s"),
            "node_switch_pause_s": kernels.get("switch_s"), "node_start_wait_s": kernels.get("start_s"),
            "node_cache_check_s": kernels.get("check_s"),
            "longest_gap_between_answers_s": round(max(gaps), 3) if gaps else None,
            "median_gap_s": round(statistics.median(gaps), 4) if gaps else None,
            "sets_sent_after_first_answer": len(after_first),
            "of_those_answered": sum(1 for s in after_first if s in answered),
            "lost_before_switch": None if switch is None else sum(1 for t in lost if t < switch - 3.0),
            "lost_within_3s_of_switch": None if switch is None else sum(1 for t in lost if t >= switch - 3.0),
            "node_dropped": status[-1].get("dropped") if status else None,
            "node_sets_dropped": status[-1].get("sets_dropped") if status else None,
            "state": kernels.get("state"), "cache_hits": kernels.get("hits"), "cache_misses": kernels.get("misses"),
            "returncode": proc.returncode,
            "log_kernel_lines": [line for line in log.read_text().splitlines() if "RPSM kernels" in line]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=2, help="cold + warm pairs")
    parser.add_argument("--rate", type=float, default=25.0, help="sets per second published")
    parser.add_argument("--after", type=float, default=4.0, help="s of sets after the kernels serve")
    parser.add_argument("--limit", type=float, default=180.0, help="s at most per run")
    parser.add_argument("--before", default=None, help="also a cold start of this commit's rpsm_node (its own "
                        "empty cache): the baseline that waits for its compile before subscribing")
    parser.add_argument("--output", type=Path, default=REPO / "bench" / "results" / "rpsm_cold_start.json")
    args = parser.parse_args()
    if args.before:
        args.before = subprocess.run(["git", "rev-parse", "--short", args.before], cwd=REPO, capture_output=True,
                                     text=True, check=True).stdout.strip()
    sets, grids = _sets(50)
    uptime = [subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()]
    runs = {"cold": [], "warm": []} | ({f"before_cold ({args.before})": []} if args.before else {})
    with tempfile.TemporaryDirectory(prefix="rpsm_cold_start_") as tmp:
        if args.before:
            tree = Path(tmp) / "before"
            tree.mkdir()
            archive = subprocess.run(["git", "archive", args.before], cwd=REPO, capture_output=True, check=True)
            subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
        for r in range(args.rounds):
            if args.before:
                cache = Path(tmp) / f"before_cache_{r}"
                cache.mkdir()
                key = f"before_cold ({args.before})"
                runs[key].append(run_once(cache, sets, grids, args.rate, args.after, args.limit, Path(tmp), tree))
                print(key, json.dumps(runs[key][-1]), flush=True)
            cache = Path(tmp) / f"cache_{r}"
            cache.mkdir()
            for kind in ("cold", "warm"):  # the warm run uses the cache its cold run's child filled
                runs[kind].append(run_once(cache, sets, grids, args.rate, args.after, args.limit, Path(tmp)))
                print(kind, json.dumps(runs[kind][-1]), flush=True)
                uptime.append(subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())

    def median(kind: str, key: str):
        values = [run[key] for run in runs[kind] if run[key] is not None]
        return round(statistics.median(values), 3) if values else None

    keys = ("first_answer_s", "kernels_serving_s", "node_switch_pause_s", "node_start_wait_s", "node_cache_check_s",
            "longest_gap_between_answers_s", "sets_sent_after_first_answer", "of_those_answered",
            "lost_before_switch", "lost_within_3s_of_switch")
    write_result(args.output, {
        "what": "rpsm_node over DDS from its spawn, NUMBA_CACHE_DIR empty (cold) vs filled by the cold run (warm); "
                f"{args.rate:g} sets/s published from the spawn; medians over rounds",
        "uptime": uptime, "rate_hz": args.rate, "rounds": args.rounds,
        "median": {kind: {key: median(kind, key) for key in keys} for kind in runs},
        "runs": runs})
    print(json.dumps({kind: {key: median(kind, key) for key in keys} for kind in runs}, indent=1))


if __name__ == "__main__":
    main()
