"""End-to-end latency and sustained rate of the graph: 4 cameras at 1000x1000, ground-truth heatmaps.

A camera emulator process (camera drivers are processes of their own) publishes, at ``RATE`` Hz, 4
rgb8 images of the H36M S9 rig (1000x1002, the body rendered from the shipped real motion clip) +
CameraInfo + the 3D ground truth, stamped with the wall clock at publication (the capture stamp).
Messages are serialized once per distinct frame and only their stamps patched. The graph is
sync_node -> fusion_node (ground_truth source, 64x64) -> rpsm_node; latency = receipt of
/human_pose_3d in this process minus its capture stamp, also given per stage (``sync/sets``,
``heatmaps/sets``). Modes: ``in_process`` (all nodes in one executor in this process) and
``processes`` (sync, fusion, rpsm each a process, Fast DDS shared-memory profile, EventsExecutor).
The graph's processes tune their heap as the product does (``ros.heap``); the emulator keeps glibc's
defaults.
``cpu_ms_per_set`` is each process's CPU time (all threads) per set sent (the emulator's while it
publishes): on 2 cores the graph can
sustain at most 2000 / (their sum) sets/s. Baseline in the same process: the 3D stage alone
(``estimate_pose`` on the same heatmaps), so ``graph_vs_core`` says what the ROS plumbing costs.
Targets (2 cores): median latency <= 50 ms, >= 25 sets/s, no set dropped. The sustained rate is the
output rate of poses after the 10 warm-up sets, (poses - 1) / (last - first arrival); a run meets the
rate target within 1 % (the two arrivals' jitter), so an offered 25 Hz is a test of the target rate.

Each method (rpsm, triangulation) runs at every offered rate in each mode; ``BENCH_EXECUTOR=single``
uses rclpy's SingleThreadedExecutor in process instead of the EventsExecutor.

Run: ``.venv/bin/python bench/bench_graph.py [--sets 150] [--rates 30,25] [--modes ...] [--methods ...]
[--repeat N]`` (about 3 minutes per repeat). Writes ``bench/results/graph.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
import zlib
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import rclpy
import torch
from geometry_msgs.msg import PoseArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from mvpose_ros.core.calibration import load_shipped_rig
from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth
from mvpose_ros.core.pose3d.estimate import estimate_pose
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.io.render import render_view
from mvpose_ros.io.synthetic import load_motion
from mvpose_ros.ros.convert import array_to_image, camera_to_camera_info
from mvpose_ros.ros.graph_params import RPSM_PARAMS, rpsm_config
from mvpose_ros.ros.heap import keep_freed_memory
from mvpose_ros.ros.image_cdr import restamp
from mvpose_ros.ros.markers import pose_array
from mvpose_ros.ros.qos import shm_profile_path, use_shm_profile
from mvpose_ros.ros.sync import ns_to_stamp, stamp_ns

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "bench" / "results" / "graph.json"
CAMS = ["cam_0", "cam_1", "cam_2", "cam_3"]
DISTINCT = 8
EXECUTOR = EventsExecutor if os.environ.get("BENCH_EXECUTOR", "events") == "events" else SingleThreadedExecutor
RPSM_OVERRIDES: dict = {}  # --rpsm-param key=value: rpsm_node parameters other than graph.yaml's
PARAMS = {"sync_node": {"cameras": CAMS, "input_qos": "reliable", "slop": 0.005},
          "fusion_node": {"cameras": CAMS, "rig_file": "h36m_S9"},
          "rpsm_node": {"cameras": CAMS, "rig_file": "h36m_S9"}}


def camera_frames(rig, motion) -> list:
    """Serialized messages of DISTINCT frames: per frame 4 images, 4 infos, 1 ground truth."""
    frames = []
    for k in range(DISTINCT):
        joints = motion.joints[k * 25]
        msgs = [(f"/{c}/image_raw", Image, serialize_message(array_to_image(render_view(cam, joints), "rgb8",
                                                                            cam.frame_id)))
                for c, cam in zip(CAMS, rig)]
        msgs += [(f"/{c}/camera_info", CameraInfo, serialize_message(camera_to_camera_info(cam)))
                 for c, cam in zip(CAMS, rig)]
        msgs.append(("/human_pose_3d/ground_truth", PoseArray, serialize_message(pose_array(joints, ns_to_stamp(0)))))
        frames.append(msgs)
    return frames


def emulate(rate: float, count: int) -> int:
    """The camera rig, as its own process (drivers are): publish ``count`` sets at ``rate`` Hz.

    Waits until every topic has a subscriber, then prints the capture stamps as one JSON line.
    """
    frames = camera_frames(load_shipped_rig("h36m_S9"), load_motion())
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("camera_emulator", context=context)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {topic: node.create_publisher(kind, topic, qos) for topic, kind, _ in frames[0]}
    deadline = time.monotonic() + 60
    while not all(p.get_subscription_count() > 0 for p in pubs.values()):
        if time.monotonic() > deadline:
            raise RuntimeError("the graph never subscribed to every camera topic")
        time.sleep(0.05)
    time.sleep(1.0)  # let every endpoint match
    sent, start, cpu = [], time.monotonic(), time.process_time()
    for k in range(count):
        time.sleep(max(0.0, start + k / rate - time.monotonic()))
        ns = time.time_ns()
        for topic, _, raw in frames[k % len(frames)]:
            pubs[topic].publish(restamp(raw, ns))
        sent.append(ns)
    print(json.dumps({"sent": sent, "cpu_s": time.process_time() - cpu}), flush=True)
    time.sleep(1.0)  # reliable delivery of the last sets
    node.destroy_node()
    context.try_shutdown()
    return 0


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` (Linux /proc), all its threads (DDS ones included)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def page_faults(pid: int) -> int:
    """Minor page faults of process ``pid`` so far (Linux /proc), all its threads."""
    return int(Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[7])


def collect(node, executor, env: dict, rate: float, count: int, procs=()) -> dict:
    """Start the camera emulator once the graph is up; gather latencies of the poses that come back.

    ``cpu_ms_per_set``: CPU time each process spent while the sets flowed, per set sent (``bench`` is
    this process: the latency probe, and in process mode the whole graph; ``emulator`` the cameras);
    ``page_faults_per_set`` the same for minor page faults (the emulator's not counted).
    """
    got, stages = {}, {"sync/sets": {}, "heatmaps/sets": {}}
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(PoseArray, "/human_pose_3d", lambda m: got.setdefault(stamp_ns(m), time.time_ns()), qos)
    for topic, seen in stages.items():
        node.create_subscription(String, topic, lambda m, seen=seen: seen.setdefault(json.loads(m.data)["stamp_ns"],
                                                                                      time.time_ns()), qos)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not node.count_publishers("/human_pose_3d"):
        executor.spin_once(timeout_sec=0.05)
        if any(p.poll() is not None for p in procs):
            raise RuntimeError("a graph process exited early")
    emulator = subprocess.Popen([sys.executable, __file__, "--emulate", "--rates", str(rate), "--sets", str(count)],
                                env=env, cwd=REPO, stdout=subprocess.PIPE, text=True)
    pids = {"bench": os.getpid()}
    pids |= {p.args[p.args.index("-m") + 1].rpartition(".")[2]: p.pid for p in procs}
    cpu_start = {name: cpu_seconds(pid) for name, pid in pids.items()}
    faults_start = {name: page_faults(pid) for name, pid in pids.items()}
    last = time.monotonic()
    while emulator.poll() is None or time.monotonic() - last < 2.0:
        size = len(got)
        executor.spin_once(timeout_sec=0.01)
        if len(got) != size or emulator.poll() is None:
            last = time.monotonic()
    cpu_end = {name: cpu_seconds(pid) for name, pid in pids.items()}
    faults = {name: (page_faults(pid) - faults_start[name]) / count for name, pid in pids.items()}
    lines = emulator.stdout.read().splitlines()
    if emulator.returncode != 0 or not lines:
        raise RuntimeError(f"the camera emulator failed (exit code {emulator.returncode})")
    report = json.loads(lines[-1])
    sent = report["sent"]
    cpu = {name: 1e3 * (cpu_end[name] - cpu_start[name]) / count for name in pids}
    cpu["emulator"] = 1e3 * report["cpu_s"] / count  # while publishing, not its start-up
    warm = sent[10:]  # the first sets pay for lazy imports and caches
    latency = [(got[s] - s) / 1e6 for s in warm if s in got]
    stage_ms = {topic: float(np.median([(seen[s] - s) / 1e6 for s in warm if s in seen])) if seen else None
                for topic, seen in stages.items()}
    arrivals = sorted(got[s] for s in warm if s in got)
    by_index = [(k, (got[s] - s) / 1e6) for k, s in enumerate(sent) if s in got]
    slowest = sorted(by_index, key=lambda item: -item[1])[:5]  # where stalls fall: start-up or mid-run
    span = (arrivals[-1] - arrivals[0]) / 1e9 if len(arrivals) > 1 else float("nan")  # first -> last pose
    return {"sets_sent": len(sent), "poses_out": len(got), "sets_dropped": len(sent) - len(got),
            "latency_ms_median": float(np.median(latency)) if latency else None,
            "latency_ms_p95": float(np.percentile(latency, 95)) if latency else None,
            "latency_ms_max": float(np.max(latency)) if latency else None,
            "sustained_sets_per_s": (len(arrivals) - 1) / span if len(arrivals) > 1 else None, "cpu_ms_per_set": cpu,
            "page_faults_per_set": faults, "dropped_set_indices": [k for k, s in enumerate(sent) if s not in got],
            "slowest_sets_ms": [[k, round(ms, 1)] for k, ms in slowest],
            "stage_latency_ms_median": stage_ms | {"/human_pose_3d": float(np.median(latency)) if latency else None}}


RATE_TARGET = 25.0
#: The output rate is (poses - 1) / (last - first arrival): their jitter moves it by a few 0.1 % over 140 sets.
RATE_TOLERANCE = 0.01


def free_domain() -> int:
    return 1 + zlib.crc32(f"bench-graph-{os.getpid()}".encode()) % 101


def graph_env(domain: int) -> dict:
    """Environment of the graph's and the emulator's processes: one domain, localhost, the shm profile."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                FASTDDS_DEFAULT_PROFILES_FILE=str(shm_profile_path()))


def in_process(rate, count, method) -> dict:
    from mvpose_ros.ros.nodes.fusion_node import FusionNode
    from mvpose_ros.ros.nodes.rpsm_node import RpsmNode
    from mvpose_ros.ros.nodes.sync_node import SyncNode

    keep_freed_memory()  # as mvpose run does for its in-process graph (the emulator keeps glibc's defaults)
    did = free_domain()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=did)
    params = PARAMS | {"rpsm_node": PARAMS["rpsm_node"] | {"method": method} | RPSM_OVERRIDES}
    nodes = [cls(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params[name].items()])
             for cls, name in ((SyncNode, "sync_node"), (FusionNode, "fusion_node"), (RpsmNode, "rpsm_node"))]
    bench = rclpy.create_node("bench", context=context)
    executor = EXECUTOR(context=context)
    for node in nodes + [bench]:
        executor.add_node(node)
    try:
        return collect(bench, executor, graph_env(did), rate, count)
    finally:
        for node in nodes + [bench]:
            node.destroy_node()
        context.try_shutdown()


def processes(rate, count, method) -> dict:
    did = free_domain()
    env = graph_env(did)
    procs = []
    for name, values in (PARAMS | {"rpsm_node": PARAMS["rpsm_node"] | {"method": method} | RPSM_OVERRIDES}).items():
        args = [a for k, v in values.items() for a in ("-p", f"{k}:={json.dumps(v)}")]
        procs.append(subprocess.Popen([sys.executable, "-m", f"mvpose_ros.ros.nodes.{name}", "--ros-args", *args],
                                      env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=did)
    bench = rclpy.create_node("bench", context=context)
    executor = EXECUTOR(context=context)
    executor.add_node(bench)
    try:
        return collect(bench, executor, env, rate, count, procs)
    finally:
        bench.destroy_node()
        context.try_shutdown()
        for proc in procs:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:  # never leave a spinning node behind to skew the next run
                proc.kill()
                proc.wait()


def core_baseline(rig, motion, method: str, repeats: int = 40) -> float:
    """Sets/s of the 3D stage alone (heatmap rendering + estimate_pose) on the same frames, same parameters."""
    grids = [heatmap_camera(c, 64, 64) for c in rig]
    config = rpsm_config({spec.name: spec.default for spec in RPSM_PARAMS} | RPSM_OVERRIDES)
    priors = LimbPriors.default()
    joints = motion.joints
    start = time.perf_counter()
    for k in range(repeats):
        estimate_pose(render_ground_truth(joints[(k % DISTINCT) * 25], grids, 2.0), grids, method, config, priors)
    return repeats / (time.perf_counter() - start)


def summarize(runs: list[dict]) -> dict:
    """Repeated runs of one configuration: each run whole, plus how many met the targets."""
    medians = [r["latency_ms_median"] for r in runs if r["latency_ms_median"] is not None]
    return {"runs": runs, "met_targets": f"{sum(r['meets_targets'] for r in runs)} of {len(runs)}",
            "latency_ms_median_per_run": medians, "latency_ms_median_of_runs": float(np.median(medians)) if medians
            else None, "sets_dropped_per_run": [r["sets_dropped"] for r in runs],
            "sustained_sets_per_s_per_run": [r["sustained_sets_per_s"] for r in runs]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=150)
    parser.add_argument("--rates", default="30,25", help="offered set rates (Hz), comma-separated")
    parser.add_argument("--modes", default="in_process,processes", help="graph layouts to run, comma-separated")
    parser.add_argument("--methods", default="rpsm,triangulation", help="3D methods to run, comma-separated")
    parser.add_argument("--out", type=Path, default=OUT, help="where the JSON goes")
    parser.add_argument("--repeat", type=int, default=1, help="runs of every configuration (the machine is noisy)")
    parser.add_argument("--rpsm-param", action="append", default=[], metavar="KEY=VALUE",
                        help="an rpsm_node parameter for every run (JSON value), e.g. passes=6")
    parser.add_argument("--emulate", action="store_true", help="be the camera emulator (internal)")
    args = parser.parse_args()
    RPSM_OVERRIDES.update({k: json.loads(v) for k, _, v in (item.partition("=") for item in args.rpsm_param)})
    use_shm_profile()
    if args.emulate:
        return emulate(float(args.rates), args.sets)
    rig, motion = load_shipped_rig("h36m_S9"), load_motion()
    results = {}
    rates = [float(r) for r in args.rates.split(",")]
    layouts = {"in_process": in_process, "processes": processes}
    for method in args.methods.split(","):
        core = core_baseline(rig, motion, method)
        results[f"core_{method}_sets_per_s"] = core
        for offered in rates:
            for mode in args.modes.split(","):
                runs = []
                for _ in range(args.repeat):
                    measured = layouts[mode](offered, args.sets, method)
                    rate = measured["sustained_sets_per_s"]
                    measured["graph_vs_core"] = rate / core if rate else None
                    measured["meets_targets"] = bool(measured["latency_ms_median"] is not None
                                                     and measured["latency_ms_median"] <= 50
                                                     and rate and rate >= RATE_TARGET * (1 - RATE_TOLERANCE)
                                                     and measured["sets_dropped"] == 0)
                    runs.append(measured)
                    print(mode, method, offered, json.dumps(measured), flush=True)
                results[f"{mode}_{method}_{offered:g}hz"] = runs[0] if len(runs) == 1 else summarize(runs)
    report = {"date": datetime.now(UTC).isoformat(timespec="seconds"), "machine": platform.node(),
              "cpu_count": os.cpu_count(), "load_average_at_end": os.getloadavg(),
              "python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
              "cameras": len(CAMS), "image_size": [rig[0].width, rig[0].height],
              "heatmap_size": [64, 64], "source": "ground_truth", "offered_rates_hz": rates, "sets": args.sets,
              "repeat": args.repeat, "rpsm_overrides": RPSM_OVERRIDES,
              "targets": {"latency_ms_median": 50, "sets_per_s": RATE_TARGET, "sets_per_s_tolerance": RATE_TOLERANCE,
                          "sets_dropped": 0},
              "results": results}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
