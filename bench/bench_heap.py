"""CPU per message of a raw subscription to 1000x1000 rgb8 images, with and without the heap tuning.

What sync_node does with every camera image: take it as serialized bytes over the shared-memory
transport. A publisher process (glibc defaults, as a camera driver) sends 3 MB images at 30 Hz; a
subscriber process takes ``--messages`` of them raw, once with ``MVPOSE_MALLOC=system`` (glibc's
defaults) and once with ``ros.heap.keep_freed_memory``, alternating ``--repeat`` times in one run
(the machine is noisy). Reports the subscriber's CPU ms per message and its minor page faults.

Run: ``.venv/bin/python bench/bench_heap.py`` (about a minute). Writes ``bench/results/heap.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import zlib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write_result  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "bench" / "results" / "heap.json"


def publish(count: int) -> int:
    import array

    import rclpy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    from mvpose_ros.ros.qos import output_qos

    with rclpy.init():
        node = rclpy.create_node("bench_heap_camera")
        pub = node.create_publisher(Image, "cam_0/image_raw", output_qos(10))
        msg = Image(height=1000, width=1000, encoding="rgb8", step=3000)
        msg.data = array.array("B", bytes(3_000_000))
        raw = serialize_message(msg)
        while pub.get_subscription_count() == 0:
            time.sleep(0.05)
        time.sleep(0.5)
        for _ in range(count):
            pub.publish(raw)
            time.sleep(1 / 30)
    return 0


def subscribe(count: int) -> int:
    import resource

    import rclpy
    from sensor_msgs.msg import Image

    from mvpose_ros.ros.heap import keep_freed_memory
    from mvpose_ros.ros.node_shell import make_executor
    from mvpose_ros.ros.qos import output_qos

    tuned = keep_freed_memory()
    with rclpy.init():
        node = rclpy.create_node("bench_heap_sync")
        got: list[int] = []
        node.create_subscription(Image, "cam_0/image_raw", lambda raw: got.append(len(raw)), output_qos(10), raw=True)
        executor = make_executor()
        executor.add_node(node)
        while not got:
            executor.spin_once(timeout_sec=0.1)
        cpu, faults, start = time.process_time(), resource.getrusage(resource.RUSAGE_SELF).ru_minflt, time.time()
        while len(got) <= count and time.time() - start < 120:
            executor.spin_once(timeout_sec=0.1)
        taken = len(got) - 1
        print(json.dumps({"tuned": tuned, "messages": taken,
                          "cpu_ms_per_message": 1e3 * (time.process_time() - cpu) / taken,
                          "page_faults_per_message": (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults)
                          / taken}))
    return 0


def one_run(heap: str, count: int, index: int) -> dict:
    from mvpose_ros.ros.qos import shm_profile_path

    domain = 1 + zlib.crc32(f"bench-heap-{os.getpid()}-{index}".encode()) % 101
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               FASTDDS_DEFAULT_PROFILES_FILE=str(shm_profile_path()))
    camera = subprocess.Popen([sys.executable, __file__, "--role", "publish", "--messages", str(count + 60)],
                              env=dict(env, MVPOSE_MALLOC="system"), cwd=REPO)
    try:
        done = subprocess.run([sys.executable, __file__, "--role", "subscribe", "--messages", str(count)],
                              env=dict(env, MVPOSE_MALLOC=heap), cwd=REPO, capture_output=True, text=True,
                              timeout=180, check=True)
    finally:
        camera.kill()
        camera.wait()
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--role", choices=("publish", "subscribe"), help="internal")
    args = parser.parse_args()
    if args.role == "publish":
        return publish(args.messages)
    if args.role == "subscribe":
        return subscribe(args.messages)
    runs: dict[str, list] = {"system": [], "tuned": []}
    for k in range(args.repeat):
        for heap in runs:
            runs[heap].append(one_run(heap if heap == "system" else "", args.messages, 2 * k + len(runs[heap])))
            print(heap, runs[heap][-1], flush=True)
    mean = {h: sum(r["cpu_ms_per_message"] for r in rs) / len(rs) for h, rs in runs.items()}
    write_result(OUT, {"benchmark": "heap", "image": "1000x1000 rgb8 (3 MB), raw subscription, shm transport, 30 Hz",
                       "runs": runs, "cpu_ms_per_message_mean": mean,
                       "ratio_system_over_tuned": mean["system"] / mean["tuned"]})
    print(json.dumps(mean), f"ratio {mean['system'] / mean['tuned']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
