"""Four 1000x1002 rgb8 cameras between two processes under each Fast DDS transport set-up: is the shipped one best?

The shipped profile (``config/fastdds_shm.xml``) registers shared memory and UDPv4. Fast DDS fragments
every sample to the smallest maximum message size of a participant's transports, so with UDPv4 beside it
a 3 MB image crosses shared memory as ~47 fragments of 64 KB. The set-ups compared, alternated ``--repeat``
times in one run (the machine is noisy):

- ``shipped``: the shipped profile;
- ``shm_only``: shared memory alone with a 16 MiB maximum message (no fragments; no other host reachable);
- ``builtin``: no profile, Fast DDS's defaults (UDPv4 + a shared-memory segment too small for these images);
- ``large_data``: ``FASTDDS_BUILTIN_TRANSPORTS=LARGE_DATA`` (UDP discovery, TCP + shared memory for data).

A camera process (glibc's heap defaults, as a driver) publishes a set of 4 serialized images at ``--rate``
Hz, all stamped with the wall clock; a subscriber process (heap tuned as the nodes are) takes them raw as
sync_node does. Reports per set the latency of the set's last image (receipt minus stamp, median and
p95) and the CPU ms of each side. ``LARGE_DATA`` with messages above 64 KB needs socket buffers beyond
the kernel's default limits (``net.core.rmem_max``); it is run with its defaults.

Run: ``.venv/bin/python bench/bench_dds_profiles.py`` (about 4 minutes). Writes ``bench/results/dds_profiles.json``.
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

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write_result  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "bench" / "results" / "dds_profiles.json"
CAMERAS = 4
SETUPS = ("shipped", "shm_only", "builtin", "large_data")

SHM_ONLY = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>bench_shm</transport_id>
        <type>SHM</type>
        <segment_size>67108864</segment_size>
        <port_queue_capacity>512</port_queue_capacity>
        <maxMessageSize>16777216</maxMessageSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="bench_shm_only" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>bench_shm</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


def publish(sets: int, rate: float) -> int:
    import array

    import rclpy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    from mvpose_ros.ros.image_cdr import restamp
    from mvpose_ros.ros.qos import output_qos

    with rclpy.init():
        node = rclpy.create_node("bench_dds_cameras")
        pubs = [node.create_publisher(Image, f"cam_{k}/image_raw", output_qos(10)) for k in range(CAMERAS)]
        msg = Image(height=1002, width=1000, encoding="rgb8", step=3000)
        msg.data = array.array("B", bytes(1002 * 3000))
        raw = serialize_message(msg)
        deadline = time.monotonic() + 60
        while not all(p.get_subscription_count() for p in pubs) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)
        start, cpu = time.monotonic(), time.process_time()
        for k in range(sets):
            time.sleep(max(0.0, start + k / rate - time.monotonic()))
            stamp = time.time_ns()
            for pub in pubs:
                pub.publish(restamp(raw, stamp))
        print(json.dumps({"cpu_ms_per_set": 1e3 * (time.process_time() - cpu) / sets}), flush=True)
        time.sleep(1.5)  # reliable delivery of the last sets
    return 0


def subscribe(sets: int) -> int:
    import numpy as np
    import rclpy
    from sensor_msgs.msg import Image

    from mvpose_ros.ros.heap import keep_freed_memory
    from mvpose_ros.ros.image_cdr import parse_image
    from mvpose_ros.ros.node_shell import make_executor
    from mvpose_ros.ros.qos import output_qos

    keep_freed_memory()
    with rclpy.init():
        node = rclpy.create_node("bench_dds_sync")
        arrivals: dict[int, list[int]] = {}

        def take(raw: bytes) -> None:
            now = time.time_ns()
            arrivals.setdefault(parse_image(raw, "cam").stamp_ns, []).append(now)

        for k in range(CAMERAS):
            node.create_subscription(Image, f"cam_{k}/image_raw", take, output_qos(10), raw=True)
        executor = make_executor()
        executor.add_node(node)
        deadline = time.monotonic() + 120
        while not arrivals and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        cpu, last = time.process_time(), time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - last < 3.0:
            size = sum(map(len, arrivals.values()))
            executor.spin_once(timeout_sec=0.1)
            if sum(map(len, arrivals.values())) != size:
                last = time.monotonic()
            if len(arrivals) >= sets and all(len(v) == CAMERAS for v in arrivals.values()):
                break
        cpu_ms = 1e3 * (time.process_time() - cpu) / max(len(arrivals), 1)
        whole = sorted(arrivals)[5:]  # the first sets pay for matching and first allocations
        latency = [(max(arrivals[s]) - s) / 1e6 for s in whole if len(arrivals[s]) == CAMERAS]
        print(json.dumps({"sets_whole": len(latency) + 5, "latency_ms_median": float(np.median(latency)),
                          "latency_ms_p95": float(np.percentile(latency, 95)), "cpu_ms_per_set": cpu_ms}))
    return 0


def one_run(setup: str, sets: int, rate: float, index: int, profile_dir: Path) -> dict:
    from mvpose_ros.ros.qos import shm_profile_path

    domain = 1 + zlib.crc32(f"bench-dds-{os.getpid()}-{index}".encode()) % 101
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("FASTDDS_BUILTIN_TRANSPORTS", None)
    if setup == "shipped":
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(shm_profile_path())
    elif setup == "shm_only":
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile_dir / "shm_only.xml")
    else:  # an empty value keeps the nodes' helper from pointing at the shipped profile
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = ""
        if setup == "large_data":
            env["FASTDDS_BUILTIN_TRANSPORTS"] = "LARGE_DATA"
    sub = subprocess.Popen([sys.executable, __file__, "--role", "subscribe", "--sets", str(sets)], env=env,
                           cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    pub = subprocess.Popen([sys.executable, __file__, "--role", "publish", "--sets", str(sets), "--rate", str(rate)],
                           env=dict(env, MVPOSE_MALLOC="system"), cwd=REPO, stdout=subprocess.PIPE,
                           stderr=subprocess.DEVNULL, text=True)
    try:
        sub_out, _ = sub.communicate(timeout=180)
        pub_out, _ = pub.communicate(timeout=60)
    finally:
        for proc in (sub, pub):
            proc.kill()
    received = json.loads(sub_out.strip().splitlines()[-1])
    sent = json.loads(pub_out.strip().splitlines()[-1])
    return {"subscriber": received, "publisher_cpu_ms_per_set": sent["cpu_ms_per_set"]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=150)
    parser.add_argument("--rate", type=float, default=25.0)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--setups", default=",".join(SETUPS))
    parser.add_argument("--role", choices=("publish", "subscribe"), help="internal")
    args = parser.parse_args()
    if args.role == "publish":
        return publish(args.sets, args.rate)
    if args.role == "subscribe":
        return subscribe(args.sets)
    setups = args.setups.split(",")
    runs: dict[str, list] = {s: [] for s in setups}
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "shm_only.xml").write_text(SHM_ONLY)
        for k in range(args.repeat):
            for s in setups:
                runs[s].append(one_run(s, args.sets, args.rate, k * len(setups) + len(runs[s]), Path(tmp)))
                print(s, json.dumps(runs[s][-1]), flush=True)
    write_result(OUT, {"benchmark": "dds_profiles", "cameras": CAMERAS, "image": "1000x1002 rgb8, raw subscription",
                       "rate_hz": args.rate, "sets": args.sets, "runs": runs})
    return 0


if __name__ == "__main__":
    sys.exit(main())
