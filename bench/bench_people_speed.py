"""Speed of the people graph on the shared real 4-camera clip (1088x1920 JPEG), every node its own process.

A camera emulator process publishes the clip's CompressedImages and CameraInfos (the bag's own CDR
bytes, restamped with the wall clock at publication: the capture stamp), in one of two modes:
``offered``, at a fixed rate (the targets' rates: is it kept, at what latency), and ``closed_loop``, a set
as soon as fewer than 2 are without a pose back (as replay_node's in-flight window: the graph's own
pace, no queue building up, so the rate is what the graph sustains and the latency its own). The graph
is sync_node -> people_2d_node (one process for all cameras, or one per camera group) -> people_node
(RPSM, tracking, filter), Fast DDS shared-memory profile, as ``ros2 run`` starts them; parameters from
``config/graph_real_multi.yaml``. Latency = receipt of ``/human_pose_3d`` in this process minus the
capture stamp; the sustained rate is (poses - 1) / (last - first arrival) after 10 warm-up sets;
``cpu_ms_per_set`` is each process's CPU (all threads) per set sent (``bench``: the latency probe),
``cpu_ms_per_pose_graph`` the graph processes' per pose out, so on 2 cores the graph can sustain at most 2000
/ that sets/s. Two people: the clip as it is (the tile search finds the bystander at the side of cam_0 /
cam_1: 6 person crops per set); one person: ``tile_every: 0`` (the whole-frame detector does not see the
bystander: 4 crops per set), ``people_per_set_median`` says what was tracked.

Configurations, each run in the same invocation: ``today`` = the 2D stage as before this benchmark
(full-size decode, one 2D process for the 4 cameras); ``reduced`` = half-size JPEG decode, one 2D
process; ``reduced_2proc`` = the same split over two 2D processes ({cam_0, cam_2} and {cam_1, cam_3}:
3 of the 6 crops each), the tile search at a constant pace (``tile_backoff`` 1: the code of 17:42);
``backoff_2proc`` = the same with the yaml's ``tile_backoff`` (sweeps that found nobody new slow the
tile search down); ``thinned_2proc`` = that and ``max_queue_delay`` 0.5 s (under overload the 2D nodes
drop the same sets, ``ros.set_thinning``); ``thinned_2proc_t1`` = that with ``set_timeout`` 1 s in the 2D
nodes and people_node (the yaml's 5 s suits the one-process ``mvpose run``: under overload a set whose
report or image DDS lost holds every newer set back for it); ``ratio_to_today`` and ``ratio_to_reduced_2proc`` compare
sustained rates of one mode and number of people.
Per run also: ``stage_ms_median``, where a set's latency goes (capture -> sync_node's set report ->
the last 2D node's report -> the pose, each as received here); ``sets_short_of_people``, sets out
with fewer people than the clip holds (a half set loses the bystander, seen by cam_0 and cam_1 only);
the 2D nodes' thinned sets and people_node's sets that no 2D node answered.
Each configuration runs ``--repeat`` times, interleaved with the others; its figures are the medians over
its runs (each run whole under ``repeats``). On a loaded host more processes also take a larger share of
the CPU from the other work (the scheduler shares per thread), which flatters the 2-process ratio there.
Targets (issue 16 item 9, 2 cores): two people >= 8 sets/s at a median latency <= 250 ms, one person
>= 12 sets/s. Other work on the host depresses absolute figures: ``load_average_1min`` is recorded
before and after every run.

Run: ``.venv/bin/python bench/bench_people_speed.py [--bag BAG] [--sets 100] [--repeat 2] [--modes ...]
[--configs ...] [--people 2 1]``.
Writes ``bench/results/people_speed.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config" / "graph_real_multi.yaml"
OUT = REPO / "bench" / "results" / "people_speed.json"
CAMS = ["cam_0", "cam_1", "cam_2", "cam_3"]
RIG = "pose2sim_single"
WARM = 10
#: Closed loop: a set without a pose this long after it went out is taken as lost (s).
_LOST_S = 5.0
#: Closed loop: sets in flight (2: the 2D and the 3D stage each work on one).
WINDOW = 2
#: Offered rate per number of people: the issue's targets.
RATES = {2: 8.0, 1: 12.0}
#: (2D process camera groups, people_2d_node overrides) of each configuration.
CONFIGS = {
    "today": ([CAMS], {"decode_reduction": 1}),
    "reduced": ([CAMS], {"decode_reduction": 2}),
    "reduced_2proc": ([["cam_0", "cam_2"], ["cam_1", "cam_3"]], {"decode_reduction": 2, "tile_backoff": 1}),
    "backoff_2proc": ([["cam_0", "cam_2"], ["cam_1", "cam_3"]], {"decode_reduction": 2}),
    "thinned_2proc": ([["cam_0", "cam_2"], ["cam_1", "cam_3"]], {"decode_reduction": 2, "max_queue_delay": 0.5}),
    "thinned_2proc_t1": ([["cam_0", "cam_2"], ["cam_1", "cam_3"]], {"decode_reduction": 2, "max_queue_delay": 0.5,
                                                                   "set_timeout": 1.0}),
}
#: people_node overrides of a configuration (beside the yaml's).
PEOPLE_OVERRIDES = {"thinned_2proc_t1": {"set_timeout": 1.0}}
#: Configurations run unless --configs says otherwise (the lead's rerun: before / after this work).
DEFAULT_CONFIGS = ["reduced_2proc", "backoff_2proc", "thinned_2proc", "thinned_2proc_t1"]


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` (Linux /proc), all its threads."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def clip_messages(bag: Path) -> list[list[tuple[str, str, bytes]]]:
    """Per frame, (topic, msgtype, CDR bytes) of every camera's CompressedImage and CameraInfo, as stored."""
    from rosbags.rosbag2 import Reader

    per_topic: dict[str, list] = {}
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic.startswith("/cam_") and conn.topic.endswith(("/image_raw/compressed", "/camera_info")):
                per_topic.setdefault(conn.topic, []).append((conn.topic, conn.msgtype, bytes(raw)))
    return [list(frame) for frame in zip(*(per_topic[t] for t in sorted(per_topic)))]


def emulate(bag: Path, rate: float, count: int, window: int = 0) -> int:
    """The cameras, as their own process: ``count`` sets of the clip at ``rate`` Hz; prints the stamps as JSON.

    window > 0: closed loop instead, as replay_node's in-flight window: a set goes out as soon as fewer than
    ``window`` sets are without a pose back (one lost for ``_LOST_S`` s stops counting), so the graph runs
    as fast as it can without a queue building up.
    """
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo, CompressedImage

    from mvpose_ros.ros.image_cdr import restamp
    from mvpose_ros.ros.node_shell import make_executor
    from mvpose_ros.ros.sync import stamp_ns

    frames = clip_messages(bag)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("camera_emulator", context=context)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    kinds = {"sensor_msgs/msg/CompressedImage": CompressedImage, "sensor_msgs/msg/CameraInfo": CameraInfo}
    pubs = {topic: node.create_publisher(kinds[kind], topic, qos) for topic, kind, _ in frames[0]}
    deadline = time.monotonic() + 120
    while not all(p.get_subscription_count() > 0 for p in pubs.values()):
        if time.monotonic() > deadline:
            raise RuntimeError("the graph never subscribed to every camera topic")
        time.sleep(0.05)
    back: set[int] = set()
    node.create_subscription(PoseArray, "/human_pose_3d", lambda m: back.add(stamp_ns(m)), qos)
    executor = make_executor(context)
    executor.add_node(node)
    time.sleep(2.0)  # let every endpoint match
    sent, start, cpu = [], time.monotonic(), time.process_time()
    out: dict[int, float] = {}
    for k in range(count):
        if window:
            while sum(1 for s, t in out.items() if s not in back and time.monotonic() - t < _LOST_S) >= window:
                executor.spin_once(timeout_sec=0.002)
        else:
            time.sleep(max(0.0, start + k / rate - time.monotonic()))
        ns = time.time_ns()
        out[ns] = time.monotonic()
        for topic, _, raw in frames[k % len(frames)]:
            pubs[topic].publish(restamp(raw, ns))
        sent.append(ns)
    print(json.dumps({"sent": sent, "cpu_s": time.process_time() - cpu}), flush=True)
    time.sleep(1.0)
    node.destroy_node()
    context.try_shutdown()
    return 0


def _node_args(values: dict) -> list[str]:
    return [a for k, v in values.items() for a in ("-p", f"{k}:={json.dumps(v)}")]


def graph_processes(groups: list[list[str]], overrides: dict, env: dict, people_overrides: dict | None = None
                    ) -> list[subprocess.Popen]:
    """sync_node, one people_2d_node per camera group, people_node; parameters from graph_real_multi.yaml."""
    config = yaml.safe_load(CONFIG.read_text())
    common = {"rig_file": RIG}
    sync = config.get("sync_node", {}).get("ros__parameters", {}) | {"cameras": CAMS, "input_qos": "reliable"}
    two_d = config["people_2d_node"]["ros__parameters"] | overrides | common
    people = config["people_node"]["ros__parameters"] | common | {"cameras": CAMS} | (people_overrides or {})
    runs = [("sync_node", "sync_node", sync)]
    runs += [("people_2d_node", f"people_2d_node_{k}", two_d | {"cameras": group}) for k, group in enumerate(groups)]
    runs.append(("people_node", "people_node", people))
    return [subprocess.Popen([sys.executable, "-m", f"mvpose_ros.ros.nodes.{module}", "--ros-args", "-r",
                              f"__node:={name}", *_node_args(values)], env=env, cwd=REPO,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            for module, name, values in runs]


def measure(bag: Path, groups, overrides: dict, rate: float, count: int, window: int = 0, people_in_clip: int = 2,
            people_overrides: dict | None = None) -> dict:
    """One run: start the graph, offer ``count`` sets at ``rate`` (or closed loop with ``window`` sets in
    flight), gather latency, rate and CPU per process.
    """
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int32MultiArray, String

    from mvpose_ros.ros.node_shell import make_executor
    from mvpose_ros.ros.qos import shm_profile_path
    from mvpose_ros.ros.sync import stamp_ns

    domain = 1 + zlib.crc32(f"bench-people-speed-{os.getpid()}-{time.time_ns()}".encode()) % 101
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               FASTDDS_DEFAULT_PROFILES_FILE=str(shm_profile_path()))
    load_before = os.getloadavg()[0]
    procs = graph_processes(groups, overrides, env, people_overrides)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("bench_people_speed", context=context)
    executor = make_executor(context)
    executor.add_node(node)
    got, people = {}, {}
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(PoseArray, "/human_pose_3d", lambda m: got.setdefault(stamp_ns(m), time.time_ns()), qos)

    def on_ids(msg) -> None:
        label = next((d.label for d in msg.layout.dim if d.label.startswith("stamp_ns=")), None)
        if label is not None:
            people[int(label.split("=")[1])] = len(msg.data)

    node.create_subscription(Int32MultiArray, "/humans_3d/ids", on_ids, qos)
    reported: dict[str, dict[int, int]] = {"sync": {}, "two_d": {}}  # stamp -> arrival here (2D: the last node's)
    status: dict[str, dict] = {}

    def on_sync(msg) -> None:
        reported["sync"].setdefault(json.loads(msg.data)["stamp_ns"], time.time_ns())

    def on_two_d(msg) -> None:
        reported["two_d"][json.loads(msg.data)["stamp_ns"]] = time.time_ns()

    def on_status(msg) -> None:
        data = json.loads(msg.data)
        status[",".join(data.get("cameras", [])) if "sets_out" in data and "source" in data else "people"] = data

    node.create_subscription(String, "/sync/sets", on_sync, qos)
    node.create_subscription(String, "/people_2d/sets", on_two_d, qos)
    latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(String, "/people_2d/status", on_status, latched)
    node.create_subscription(String, "/humans_3d/status", on_status, latched)
    names = ["sync_node"] + [f"people_2d_node_{k}" for k in range(len(groups))] + ["people_node"]
    try:
        deadline = time.monotonic() + 120
        while not node.count_publishers("/human_pose_3d"):
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                errors = [p.stderr.read() if p.poll() is not None else "" for p in procs]
                raise RuntimeError(f"the graph did not start: {errors}")
        emulator = subprocess.Popen([sys.executable, __file__, "--emulate", str(bag), "--rate", str(rate),
                                     "--sets", str(count), "--window", str(window)], env=env, cwd=REPO,
                                    stdout=subprocess.PIPE, text=True)
        pids = dict(zip(names, (p.pid for p in procs))) | {"bench": os.getpid()}
        cpu_start = {name: cpu_seconds(pid) for name, pid in pids.items()}
        last = time.monotonic()
        while emulator.poll() is None or time.monotonic() - last < 3.0:
            size = len(got)
            executor.spin_once(timeout_sec=0.01)
            if len(got) != size or emulator.poll() is None:
                last = time.monotonic()
        cpu = {name: 1e3 * (cpu_seconds(pid) - cpu_start[name]) / count for name, pid in pids.items()}
        end = time.monotonic() + 1.5  # the latest status of every node (published every status_period)
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        lines = emulator.stdout.read().splitlines()
        if emulator.returncode != 0 or not lines:
            raise RuntimeError(f"the camera emulator failed (exit code {emulator.returncode})")
        report = json.loads(lines[-1])
    finally:
        node.destroy_node()
        context.try_shutdown()
        for proc in procs:
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    sent = report["sent"]
    cpu["emulator"] = 1e3 * report["cpu_s"] / count
    warm = sent[WARM:]
    latency = [(got[s] - s) / 1e6 for s in warm if s in got]
    arrivals = sorted(got[s] for s in warm if s in got)
    span = (arrivals[-1] - arrivals[0]) / 1e9 if len(arrivals) > 1 else float("nan")
    counts = [people[s] for s in warm if s in people]
    stages = {"sync": [], "two_d": [], "three_d": []}
    for s in warm:
        if s in got and s in reported["sync"] and s in reported["two_d"]:
            stages["sync"].append((reported["sync"][s] - s) / 1e6)
            stages["two_d"].append((reported["two_d"][s] - reported["sync"][s]) / 1e6)
            stages["three_d"].append((got[s] - reported["two_d"][s]) / 1e6)
    people_status = status.pop("people", {})
    return {"offered_rate": None if window else rate, "in_flight_window": window or None, "sets_sent": len(sent),
            "poses_out": len(got), "sets_dropped": len(sent) - len(got),
            "sustained_sets_per_s": (len(arrivals) - 1) / span if len(arrivals) > 1 else None,
            "latency_ms_median": float(np.median(latency)) if latency else None,
            "latency_ms_p95": float(np.percentile(latency, 95)) if latency else None,
            "people_per_set_median": float(np.median(counts)) if counts else None,
            "sets_short_of_people": int(sum(c < people_in_clip for c in counts)),
            "stage_ms_median": {k: float(np.median(v)) if v else None for k, v in stages.items()},
            "thinned_2d": {k: v.get("dropped", {}).get("thinned", 0) for k, v in status.items()},
            "unanswered_sets_people_node": people_status.get("dropped", {}).get("no_cameras_reported", 0),
            "sets_partial_people_node": people_status.get("sets_partial"),
            "cpu_ms_per_set": cpu, "cpu_ms_per_pose_graph": sum(v for k, v in cpu.items() if k in names)
            * len(sent) / max(1, len(got)), "cpu_ms_per_set_graph": sum(v for k, v in cpu.items() if k in names),
            "load_average_1min": [load_before, os.getloadavg()[0]]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bag")
    parser.add_argument("--sets", type=int, default=100)
    parser.add_argument("--configs", nargs="+", default=DEFAULT_CONFIGS, choices=list(CONFIGS))
    parser.add_argument("--people", nargs="+", type=int, default=[2, 1], choices=[1, 2])
    parser.add_argument("--out", default=str(OUT))
    parser.add_argument("--emulate")
    parser.add_argument("--rate", type=float)
    parser.add_argument("--window", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=2, help="runs of each configuration, interleaved")
    parser.add_argument("--modes", nargs="+", default=["closed_loop", "offered"], choices=["closed_loop", "offered"])
    args = parser.parse_args()
    if args.emulate:
        return emulate(Path(args.emulate), args.rate, args.sets, args.window)
    from bench_people_profile import convert_clip

    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    result = {"clip": "shared/data/video/pose2sim_single", "config": str(CONFIG.relative_to(REPO)),
              "uptime_before": uptime, "sets": args.sets, "warm_up_sets": WARM, "runs": {}}
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(args.bag) if args.bag else convert_clip(Path(tmp) / "clip")
        for mode in args.modes:
            for n in args.people:
                runs = result["runs"].setdefault(mode, {}).setdefault(f"{n}_people", {})
                window = WINDOW if mode == "closed_loop" else 0
                for repeat in range(args.repeat):  # configurations interleaved, so a drifting load hits each alike
                    for name in args.configs:
                        groups, overrides = CONFIGS[name]
                        overrides = overrides | ({"tile_every": 0} if n == 1 else {})
                        run = measure(bag, groups, overrides, RATES[n], args.sets, window, n,
                                      PEOPLE_OVERRIDES.get(name))
                        entry = runs.setdefault(name, {"processes_2d": len(groups), "camera_groups": groups,
                                                       "people_2d_overrides": overrides,
                                                       "people_node_overrides": PEOPLE_OVERRIDES.get(name, {}),
                                                       "repeats": []})
                        entry["repeats"].append(run)
                        print(mode, n, name, repeat, {k: run[k] for k in (
                            "sustained_sets_per_s", "latency_ms_median", "sets_dropped", "cpu_ms_per_pose_graph",
                            "sets_short_of_people", "stage_ms_median", "thinned_2d", "load_average_1min")},
                              flush=True)
                for entry in runs.values():
                    for key in ("sustained_sets_per_s", "latency_ms_median", "cpu_ms_per_pose_graph",
                                "people_per_set_median", "sets_dropped", "sets_short_of_people"):
                        values = [r[key] for r in entry["repeats"] if r[key] is not None]
                        entry[key] = float(np.median(values)) if values else None
                for base in ("today", "reduced_2proc"):
                    rate = runs.get(base, {}).get("sustained_sets_per_s")
                    for name, entry in runs.items():
                        if rate and name != base and entry["sustained_sets_per_s"]:
                            entry[f"ratio_to_{base}"] = entry["sustained_sets_per_s"] / rate
    result["uptime_after"] = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    write_result(Path(args.out), result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
