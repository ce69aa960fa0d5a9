"""CPU per received message of rclpy's executors, as node processes use them (``MVPOSE_EXECUTOR``).

A publisher process sends 3,000 small std_msgs/String messages at 1 kHz. The subscriber, this
process, has one subscription to them plus ``--extra`` idle subscriptions (a graph node has about a
dozen), and spins with bounded ``spin_once`` calls, as ``ros.node_shell.spin_node`` does. It reports
its CPU time per message received. The SingleThreadedExecutor rebuilds its wait set in Python on
every spin, and its cost grows with the number of entities; the EventsExecutor dispatches from C++.

Run: ``.venv/bin/python bench/bench_executor.py`` (about 30 s). Writes ``bench/results/executor.json``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import zlib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write_result  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "executor.json"
MESSAGES = 3000


def publish() -> int:
    """Child process: wait for the subscriber, then send MESSAGES strings at about 1 kHz."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    rclpy.init()
    node = rclpy.create_node("executor_bench_publisher")
    pub = node.create_publisher(String, "/executor_bench", QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    while not pub.get_subscription_count():
        time.sleep(0.05)
    time.sleep(1.0)
    for _ in range(MESSAGES):
        pub.publish(String(data="x" * 100))
        time.sleep(0.001)
    time.sleep(1.0)
    return 0


def measure(executor_kind: str, extra: int, domain: int) -> dict:
    """CPU ms per message of one executor kind in this process."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from mvpose_ros.ros.node_shell import EXECUTOR_ENV, make_executor

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ[EXECUTOR_ENV] = executor_kind
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("executor_bench", context=context)
    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    for k in range(extra):
        node.create_subscription(String, f"/executor_bench_idle_{k}", lambda _msg: None, qos)
    count = [0]
    node.create_subscription(String, "/executor_bench", lambda _msg: count.__setitem__(0, count[0] + 1), qos)
    executor = make_executor(context)
    executor.add_node(node)
    proc = subprocess.Popen([sys.executable, __file__, "--publish"], env=env)
    try:
        while count[0] == 0:
            executor.spin_once(timeout_sec=0.1)
        cpu, first = time.process_time(), count[0]
        while proc.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        received = count[0] - first
        return {"messages": count[0], "cpu_ms_per_message": 1e3 * (time.process_time() - cpu) / max(received, 1)}
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
        context.try_shutdown()


def main() -> int:
    if "--publish" in sys.argv:
        return publish()
    from mvpose_ros.ros.qos import use_shm_profile

    use_shm_profile()
    domain = 1 + zlib.crc32(f"bench-executor-{os.getpid()}".encode()) % 101
    results = {}
    for extra in (0, 12):
        for kind in ("single", "events"):
            results[f"{kind}_{extra}_idle_subscriptions"] = measure(kind, extra, domain)
            print(kind, extra, results[f"{kind}_{extra}_idle_subscriptions"], flush=True)
    for extra in (0, 12):
        single = results[f"single_{extra}_idle_subscriptions"]["cpu_ms_per_message"]
        events = results[f"events_{extra}_idle_subscriptions"]["cpu_ms_per_message"]
        results[f"single_over_events_{extra}_idle"] = single / events
    write_result(OUT, {"benchmark": "executor", "messages_sent": MESSAGES, "rate_hz": 1000, "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
