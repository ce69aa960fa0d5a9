"""Soak: many synchronized sets through sync_node -> fusion_node -> rpsm_node in one process, nothing lost.

A driver node publishes, per set, 4 rgb8 images of 64x48 + their CameraInfo (the real H36M S9 rig
scaled to 64x48) + the 3D ground truth (real shipped motion), stamped 33 ms apart, from a thread. At
most ``in_flight`` sets are out without a pose back (closed loop, like replay_node's ``max_in_flight``),
so the run measures the graph's steady state rather than an overload. fusion_node uses the
ground-truth source (32x24 heatmaps, no preview); rpsm_node uses method ``triangulation`` (for speed:
the soak is about the plumbing, not the 3D search). RSS of the process is sampled every ``sample``
sets. At the end every node's status is read and the accounting checked:
``sets_sent == poses_out + counted drops`` (sync, fusion and rpsm drop counters), i.e. no set lost
silently. A set is written off as lost after ``in_flight_timeout`` s without a pose (counted apart).

Run: ``nice .venv/bin/python bench/bench_soak.py [--sets 20000]``; writes ``bench/results/soak.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
import threading
import time
import zlib
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402

from mvpose_ros.core.calibration import load_shipped_rig  # noqa: E402
from mvpose_ros.io.synthetic import load_motion  # noqa: E402
from mvpose_ros.ros.convert import array_to_image, camera_to_camera_info  # noqa: E402
from mvpose_ros.ros.markers import pose_array  # noqa: E402
from mvpose_ros.ros.qos import use_shm_profile  # noqa: E402
from mvpose_ros.ros.sync import ns_to_stamp, stamp_ns  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "bench" / "results" / "soak.json"
CAMS = ["cam_0", "cam_1", "cam_2", "cam_3"]
DISTINCT = 16
STATUS_TOPICS = {"sync": "/sync/status", "fusion": "/heatmaps/status", "rpsm": "/human_pose_3d/status"}


def rss_mib() -> float:
    """Resident set size of this process (MiB), from /proc."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def with_stamp(raw: bytes, ns: int) -> bytes:
    """CDR bytes of a message whose first field is a Header, with its stamp replaced (little endian)."""
    return raw[:4] + struct.pack("<iI", ns // 10**9, ns % 10**9) + raw[12:]


def prepare_frames(width: int = 64, height: int = 48) -> list[list[tuple[str, type, bytes]]]:
    """Serialized messages of DISTINCT frames: per frame 4 images, 4 infos, 1 ground truth (stamps patched later)."""
    rig, motion = load_shipped_rig("h36m_S9"), load_motion()
    small = [cam.scaled(width / cam.width, height / cam.height) for cam in rig]
    pixels = np.zeros((height, width, 3), np.uint8)
    frames = []
    for k in range(DISTINCT):
        joints = motion.joints[(k * 7) % len(motion.joints)]
        msgs = [(f"/{c}/image_raw", Image, serialize_message(array_to_image(pixels, "rgb8", cam.frame_id)))
                for c, cam in zip(CAMS, small)]
        msgs += [(f"/{c}/camera_info", CameraInfo, serialize_message(camera_to_camera_info(cam)))
                 for c, cam in zip(CAMS, small)]
        msgs.append(("/human_pose_3d/ground_truth", PoseArray, serialize_message(pose_array(joints, ns_to_stamp(0)))))
        frames.append(msgs)
    return frames


def node_params(method: str = "triangulation") -> dict[str, dict]:
    """Parameters of the three nodes for the soak (fast status so the final counters are fresh)."""
    return {"sync_node": {"cameras": CAMS, "input_qos": "reliable", "slop": 0.005, "status_period": 0.2},
            "fusion_node": {"cameras": CAMS, "rig_file": "h36m_S9", "heatmap_width": 32, "heatmap_height": 24,
                            "publish_preview": False, "status_period": 0.2},
            "rpsm_node": {"cameras": CAMS, "rig_file": "h36m_S9", "method": method, "status_period": 0.2}}


class Driver:
    """Publishes ``count`` sets from a thread, at most ``in_flight`` without a pose back; samples RSS."""

    def __init__(self, node, frames, count: int, in_flight: int, timeout: float, sample: int) -> None:
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.pubs = {topic: node.create_publisher(kind, topic, qos) for topic, kind, _ in frames[0]}
        self.frames, self.count, self.in_flight, self.timeout, self.sample = frames, count, in_flight, timeout, sample
        self.out: dict[int, float] = {}  # stamp -> monotonic publish time, until its pose comes back
        self.poses, self.written_off, self.sent = 0, 0, 0
        self.rss: list[tuple[int, float]] = []
        self.cv = threading.Condition()
        node.create_subscription(PoseArray, "/human_pose_3d", self._on_pose,
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.thread = threading.Thread(target=self.run, daemon=True)

    def ready(self) -> bool:
        return all(p.get_subscription_count() > 0 for p in self.pubs.values())

    def _on_pose(self, msg: PoseArray) -> None:
        with self.cv:
            if self.out.pop(stamp_ns(msg), None) is not None:
                self.poses += 1
            self.cv.notify_all()

    def _wait_for_room(self) -> None:
        with self.cv:
            while len(self.out) >= self.in_flight:
                oldest = min(self.out)
                if time.monotonic() - self.out[oldest] > self.timeout:
                    del self.out[oldest]
                    self.written_off += 1
                    continue
                self.cv.wait(0.01)

    def run(self) -> None:
        base = 10**12
        for k in range(self.count):
            if k % self.sample == 0:
                self.rss.append((k, rss_mib()))
            self._wait_for_room()
            ns = base + k * 33_000_000
            with self.cv:
                self.out[ns] = time.monotonic()
            for topic, _, raw in self.frames[k % len(self.frames)]:
                self.pubs[topic].publish(with_stamp(raw, ns))
            self.sent += 1
        with self.cv:
            end = time.monotonic() + self.timeout
            while self.out and time.monotonic() < end:
                self.cv.wait(0.05)
        self.rss.append((self.count, rss_mib()))


def run_soak(count: int, in_flight: int = 4, timeout: float = 5.0, sample: int = 1000, method: str = "triangulation",
             domain: int | None = None) -> dict:
    """Push ``count`` sets through the chain; return counts, node statuses, RSS samples and the accounting."""
    from mvpose_ros.ros.nodes.fusion_node import FusionNode
    from mvpose_ros.ros.nodes.rpsm_node import RpsmNode
    from mvpose_ros.ros.nodes.sync_node import SyncNode

    use_shm_profile()
    frames = prepare_frames()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain or 1 + zlib.crc32(f"soak-{os.getpid()}".encode()) % 101)
    params = node_params(method)
    nodes = [cls(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params[name].items()])
             for cls, name in ((SyncNode, "sync_node"), (FusionNode, "fusion_node"), (RpsmNode, "rpsm_node"))]
    bench = rclpy.create_node("soak_driver", context=context)
    status: dict[str, dict] = {}
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    for key, topic in STATUS_TOPICS.items():
        bench.create_subscription(String, topic, lambda m, k=key: status.__setitem__(k, json.loads(m.data)), latched)
    executor = EventsExecutor(context=context)
    for node in nodes + [bench]:
        executor.add_node(node)
    driver = Driver(bench, frames, count, in_flight, timeout, sample)
    start = time.monotonic()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not driver.ready():
            executor.spin_once(timeout_sec=0.05)
        spin_for(executor, 0.5)
        driver.thread.start()
        while driver.thread.is_alive():
            executor.spin_once(timeout_sec=0.01)
        spin_for(executor, 1.0)  # the last status reports
        for node in nodes:
            node.publish_status()
        spin_for(executor, 0.5)
    finally:
        executor.shutdown()
        for node in nodes + [bench]:
            node.destroy_node()
        context.try_shutdown()
    return summarize(driver, status, time.monotonic() - start, method)


def spin_for(executor, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def counted_drops(status: dict[str, dict]) -> dict[str, int]:
    """Sets each node counted as dropped, by node and reason (sync: set clusters; others: assembler + node)."""
    out = {}
    for reason, n in status.get("sync", {}).get("sets_dropped", {}).items():
        out[f"sync.{reason}"] = n
    for key in ("fusion", "rpsm"):
        st = status.get(key, {})
        for reason, n in (st.get("sets_dropped", {}) | st.get("dropped", {})).items():
            out[f"{key}.{reason}"] = out.get(f"{key}.{reason}", 0) + n
    return out


def summarize(driver: Driver, status: dict[str, dict], seconds: float, method: str) -> dict:
    """The soak's figures: sets, poses, drops, accounting, RSS samples, rate."""
    drops = counted_drops(status)
    rss = driver.rss
    invalid = {k: sum(st.get("invalid", {}).values()) for k, st in status.items()}
    return {
        "sets_sent": driver.sent, "poses_out": driver.poses, "rpsm_poses_out": status.get("rpsm", {}).get("poses_out"),
        "drops_counted": drops, "written_off_without_pose": driver.written_off,
        "accounted": driver.sent == driver.poses + sum(drops.values()),
        "silently_lost": driver.sent - driver.poses - sum(drops.values()),
        "invalid_inputs": invalid,
        "rss_mib": [{"sets": k, "rss_mib": round(v, 1)} for k, v in rss],
        "rss_start_mib": round(rss[1][1] if len(rss) > 2 else rss[0][1], 1),  # after the first sample's warm-up
        "rss_middle_mib": round(rss[len(rss) // 2][1], 1), "rss_end_mib": round(rss[-1][1], 1),
        "seconds": round(seconds, 1), "sets_per_s": round(driver.sent / seconds, 1), "rpsm_method": method,
        "status": status,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=20000)
    parser.add_argument("--in-flight", type=int, default=4)
    parser.add_argument("--sample", type=int, default=1000)
    args = parser.parse_args()
    result = run_soak(args.sets, args.in_flight, sample=args.sample)
    payload = {"chain": "driver -> sync_node -> fusion_node (ground_truth, 32x24) -> rpsm_node, one process, "
                        "EventsExecutor", "cameras": len(CAMS), "image_size": [64, 48], **result}
    write_result(OUT, payload)
    print(json.dumps({k: v for k, v in payload.items() if k not in ("status", "rss_mib")}, indent=1))
    return 0 if result["accounted"] else 1


if __name__ == "__main__":
    sys.exit(main())
