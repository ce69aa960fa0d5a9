"""Overload: heatmap sets offered to rpsm_node faster than it estimates; what it processes, drops, keeps.

A driver publishes, from a thread at ``rate`` sets/s, per set 4 ground-truth heatmaps (32x24, the real
H36M S9 rig and shipped motion) + their CameraInfo + the ``heatmaps/sets`` report, with the same QoS as
fusion_node (reliable, keep last 10). rpsm_node runs in the same process (one executor). Measured per
offered rate: sets offered, poses out, sets the node began (status ``sets_seen``) and counted as
dropped (``sets_dropped`` + ``dropped``; ``sets_unreported``: sets flushed without their report), and
``seen_accounted``: every set begun is a pose, a counted drop or still pending. Sets overwritten in
the DDS keep-last histories before the node saw any part of them (offered - ``sets_seen``) are
reported by rclpy nowhere (docs/reliability.md). Also the largest ``pending`` (assembler) seen in
status, whether the newest set came out, RSS before/after. Baseline in the same process: the
node's rate at the lowest offered rate (it keeps up there).

Run: ``nice .venv/bin/python bench/bench_overload.py [--seconds 4] [--rates 20,100,400,1600]``;
writes ``bench/results/overload.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
import zlib
from pathlib import Path

import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402
from bench_soak import CAMS, rss_mib, with_stamp  # noqa: E402

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.core.heatmaps.grid import heatmap_camera, render_ground_truth  # noqa: E402
from mvpose_ros.io.synthetic import load_motion  # noqa: E402
from mvpose_ros.ros.convert import camera_to_camera_info  # noqa: E402
from mvpose_ros.ros.heatmap_msgs import heatmaps_to_image  # noqa: E402
from mvpose_ros.ros.qos import output_qos, use_shm_profile  # noqa: E402
from mvpose_ros.ros.sync import stamp_ns  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "bench" / "results" / "overload.json"
DISTINCT = 8
PERIOD_NS = 10_000_000  # 10 ms of stamp time between sets


def prepare_heatmap_sets() -> list[list[tuple[str, type, bytes]]]:
    """Serialized heatmaps + heatmap CameraInfo of DISTINCT frames, 4 views each (stamps patched later)."""
    rig, motion = load_shipped_rig("h36m_S9"), load_motion()
    grids = [heatmap_camera(c, 32, 24) for c in rig]
    frames = []
    for k in range(DISTINCT):
        maps = render_ground_truth(motion.joints[k * 10], grids, 2.0)
        msgs = [(f"/{c}/heatmaps", Image, serialize_message(heatmaps_to_image(maps[v], grids[v].frame_id, None)))
                for v, c in enumerate(CAMS)]
        msgs += [(f"/{c}/heatmaps/camera_info", CameraInfo, serialize_message(camera_to_camera_info(grids[v])))
                 for v, c in enumerate(CAMS)]
        frames.append(msgs)
    return frames


def flood_rpsm(rate: float, count: int, method: str = "rpsm", domain: int | None = None, frames=None) -> dict:
    """Offer ``count`` heatmap sets at ``rate`` sets/s to an in-process rpsm_node; return what became of them."""
    from mvpose_ros.ros.nodes.rpsm_node import RpsmNode

    use_shm_profile()
    frames = frames or prepare_heatmap_sets()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain or 1 + zlib.crc32(f"overload-{os.getpid()}".encode()) % 101)
    node = RpsmNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in {
        "cameras": CAMS, "rig_file": "h36m_S9", "method": method, "status_period": 0.05, "set_timeout": 0.3}.items()])
    driver = rclpy.create_node("overload_driver", context=context)
    pubs = {topic: driver.create_publisher(kind, topic, output_qos(10)) for topic, kind, _ in frames[0]}
    report_pub = driver.create_publisher(String, "/heatmaps/sets", output_qos(10))
    got = {"poses": [], "status": []}
    driver.create_subscription(PoseArray, "/human_pose_3d", lambda m: got["poses"].append(stamp_ns(m)),
                               QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    driver.create_subscription(String, "/human_pose_3d/status", lambda m: got["status"].append(json.loads(m.data)),
                               QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                          durability=DurabilityPolicy.TRANSIENT_LOCAL))
    executor = SingleThreadedExecutor(context=context)
    for n in (node, driver):
        executor.add_node(n)
    sent: list[int] = []

    def publish_set(k: int) -> None:
        ns = 10**12 + k * PERIOD_NS
        for topic, _, raw in frames[k % len(frames)]:
            pubs[topic].publish(with_stamp(raw, ns))
        report_pub.publish(String(data=json.dumps({"stamp_ns": ns, "cameras": CAMS})))
        sent.append(ns)

    def publish() -> None:
        start = time.monotonic()
        for k in range(1, count + 1):
            time.sleep(max(0.0, start + k / rate - time.monotonic()))
            publish_set(k)

    thread = threading.Thread(target=publish, daemon=True)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not all(
                p.get_subscription_count() for p in [*pubs.values(), report_pub]):
            executor.spin_once(timeout_sec=0.05)
        spin_for(executor, 0.3)
        publish_set(0)  # priming set: the node knows the report stream from its first number on
        while time.monotonic() < deadline and not got["poses"]:
            executor.spin_once(timeout_sec=0.05)
        got["poses"].clear()
        sent.clear()
        rss_before, start = rss_mib(), time.monotonic()
        thread.start()
        while thread.is_alive():
            executor.spin_once(timeout_sec=0.01)
        offered_s = time.monotonic() - start
        drain_end = time.monotonic() + 30
        while time.monotonic() < drain_end and (got["poses"] or [0])[-1] != sent[-1]:
            executor.spin_once(timeout_sec=0.01)  # drain: what is still queued is estimated or flushed
        spin_for(executor, 1.0)
        node.publish_status()
        spin_for(executor, 0.2)
        seconds, rss_after = time.monotonic() - start, rss_mib()
    finally:
        executor.shutdown()
        for n in (node, driver):
            n.destroy_node()
        context.try_shutdown()
    status = got["status"][-1]
    for key in ("poses_out", "sets_emitted", "sets_seen"):
        status[key] -= 1  # the priming set
    counted = sum(status["sets_dropped"].values()) + sum(status["dropped"].values())
    return {"offered_sets_per_s": round(count / offered_s, 1), "sets_offered": count, "poses_out": len(got["poses"]),
            "node_poses_out": status["poses_out"], "processed_sets_per_s": round(len(got["poses"]) / seconds, 1),
            "dropped_counted": counted, "dropped_by_reason": status["sets_dropped"] | status["dropped"],
            "sets_unreported": status["sets_unreported"],  # flushed without their report (in the counts above)
            "sets_seen": status["sets_seen"], "pending_at_end": status["pending"],
            "seen_accounted": status["sets_seen"] == status["sets_emitted"] + status["sets_dropped"].get(
                "incomplete", 0) + status["pending"] and status["sets_emitted"] == status["poses_out"] + sum(
                status["dropped"].values()),
            "overwritten_before_node": count - status["sets_seen"],
            "max_pending_seen": max(s["pending"] for s in got["status"]), "pending_bound": node.sets.max_pending,
            "newest_set_out": bool(got["poses"]) and got["poses"][-1] == sent[-1],
            "poses_in_stamp_order": got["poses"] == sorted(got["poses"]),
            "rss_before_mib": round(rss_before, 1), "rss_after_mib": round(rss_after, 1), "method": method}


def spin_for(executor, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="offered load per rate (s)")
    parser.add_argument("--rates", default="20,100,400,1600", help="offered sets/s, comma-separated")
    parser.add_argument("--method", default="rpsm")
    args = parser.parse_args()
    frames = prepare_heatmap_sets()
    flood_rpsm(20, 20, args.method, frames=frames)  # warm-up: lazy imports, caches
    results = {}
    for rate in (float(r) for r in args.rates.split(",")):
        results[f"{rate:g}_per_s"] = flood_rpsm(rate, max(1, round(rate * args.seconds)), args.method, frames=frames)
        print(rate, json.dumps(results[f"{rate:g}_per_s"]), flush=True)
    baseline = results[next(iter(results))]["processed_sets_per_s"]
    for r in results.values():
        r["processed_vs_lowest_rate"] = round(r["processed_sets_per_s"] / baseline, 2) if baseline else None
    write_result(OUT, {"node": "rpsm_node, in process, SingleThreadedExecutor", "cameras": len(CAMS),
                       "heatmap_size": [32, 24], "subscription_depth": 10, "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
