"""Live cameras and the graph in one process: camera nodes -> sync -> fusion -> rpsm, one executor.

``run_live`` starts one ``camera_node`` per source (``cam_<i>`` for the i-th source, standing for the
rig camera named in ``rig_cameras`` or else the i-th rig camera), the sync, fusion and rpsm nodes with
their sections of the parameter file (``config/graph_live.yaml``: the pretrained detector as 2D stage)
and the rig file for world poses, and publishes the rig latched on ``/rig/calibration`` so a recording
of the session (``record``) is self-contained. Every camera node reads the file's ``camera_node``
section (its own ``source``, ``camera`` and ``rig_camera`` set here); video files stand in for one
synchronized rig: their first frames are captured at one shared start time, 2 s after the session
began, and they stop at their end unless the file sets ``at_end``. It runs for ``duration`` s, until
Ctrl-C, or, when every camera's capture stopped (video files with ``at_end: stop``), until the graph
is idle. Latency of a pose = its receipt minus its capture stamp (wall clock, same machine): capture
to 3D pose, the figure that matters live.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.parameter import Parameter
from std_msgs.msg import String

from mvpose_ros.core.calibration.rig_yaml import rig_yaml_text
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.camera_stream import source_kind
from mvpose_ros.ros.camera_source import CAMERA_PARAMS
from mvpose_ros.ros.graph import node_overrides, output_topics
from mvpose_ros.ros.heap import keep_freed_memory
from mvpose_ros.ros.node_shell import make_executor
from mvpose_ros.ros.params import load_params_file, validate_all
from mvpose_ros.ros.qos import output_qos, status_qos
from mvpose_ros.ros.rig_source import RIG_TOPIC, load_rig_spec
from mvpose_ros.ros.sync import stamp_ns

__all__ = ["camera_overrides", "run_live"]


def camera_overrides(config: str | Path | None, source: str, index: int, rig_file: str, rig_camera: str,
                     file_start: dict) -> list[Parameter]:
    """Validated parameters of the camera node of ``source``: the file's ``camera_node`` section + its own.

    ``file_start``: for a video file, its ``start_ns`` (files of one session start together) and ``at_end``.
    """
    values = load_params_file(config, "camera_node") if config else {}
    values |= {"source": str(source), "camera": f"cam_{index}", "rig_file": str(rig_file), "rig_camera": rig_camera}
    values |= {k: v for k, v in file_start.items() if k not in values or k == "start_ns"}
    checked = validate_all(CAMERA_PARAMS, values, f"camera_node cam_{index}")
    return [Parameter(k, value=v) for k, v in checked.items() if k in values]


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def run_live(config: str | Path | None, rig: str | Path, sources: Sequence[str], rig_cameras: Sequence[str] = (),
             duration: float | None = None, record: str | Path | None = None, domain_id: int | None = None,
             idle_s: float = 3.0, torch_threads: int | None = None) -> dict:
    """Run cameras + graph until ``duration`` s, Ctrl-C, or all captures stopped and the stages idle ``idle_s`` s
    (at least fusion's set_timeout). ``torch_threads`` (None: the parameter file's) overrides fusion_node's and
    rpsm_node's.

    Video files stop at their end (``at_end: stop``) unless the parameter file says otherwise; devices and
    streams reconnect. Returns the session's summary. Raises MvposeError for a bad source, rig or file.
    """
    from mvpose_ros.ros.nodes.camera_node import CameraNode
    from mvpose_ros.ros.nodes.fusion_node import FusionNode
    from mvpose_ros.ros.nodes.rpsm_node import RpsmNode
    from mvpose_ros.ros.nodes.sync_node import SyncNode
    from mvpose_ros.ros.recorder import BagRecorder

    if not sources:
        raise MvposeError("--cameras: give at least one camera source")
    if rig_cameras and len(rig_cameras) != len(sources):
        raise MvposeError(f"--rig-cameras: {len(rig_cameras)} names for {len(sources)} camera sources")
    kinds = [source_kind(s) for s in sources]
    rig_model = load_rig_spec(str(rig))
    files_start = {"start_ns": time.time_ns() + 2_000_000_000, "at_end": "stop"}  # once every node is up
    cameras = [f"cam_{i}" for i in range(len(sources))]
    cams = {"cameras": cameras}
    keep_freed_memory()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    nodes, received, latencies, started = [], {}, [], time.monotonic()
    try:
        recorder = None
        if record is not None:
            kinds_of = (("image_raw/compressed", "sensor_msgs/msg/CompressedImage"),
                        ("camera_info", "sensor_msgs/msg/CameraInfo"))
            inputs = [(f"/{c}/{t}", kind, output_qos(50)) for c in cameras for t, kind in kinds_of]
            inputs.append((RIG_TOPIC, "std_msgs/msg/String", status_qos()))
            recorder = BagRecorder(record, output_topics(cameras, False) + inputs, context=context)
            nodes.append(recorder)
        announcer = rclpy.create_node("rig_announcer", context=context)
        nodes.append(announcer)
        announcer.create_publisher(String, RIG_TOPIC, status_qos()).publish(String(data=rig_yaml_text(rig_model)))

        def make(cls, node, extra):
            nodes.append(cls(context=context, parameter_overrides=node_overrides(config, node, extra)))
            return nodes[-1]

        sync = make(SyncNode, "sync_node", cams)
        threads = {} if torch_threads is None else {"torch_threads": torch_threads}
        fusion = make(FusionNode, "fusion_node", cams | {"rig_file": str(rig)} | threads)
        rpsm = make(RpsmNode, "rpsm_node", cams | {"rig_file": str(rig)} | threads)
        listener = rclpy.create_node("pose_listener", context=context)
        nodes.append(listener)

        def on_pose(msg: PoseArray) -> None:
            stamp = stamp_ns(msg)
            received.setdefault(stamp, time.monotonic())
            latencies.append((time.time_ns() - stamp) * 1e-6)

        listener.create_subscription(PoseArray, "/human_pose_3d", on_pose, output_qos(50))
        camera_nodes = []
        for i, (source, kind) in enumerate(zip(sources, kinds)):
            params = camera_overrides(config, source, i, str(rig), rig_cameras[i] if rig_cameras else "",
                                      files_start if kind == "file" else {})
            camera_nodes.append(CameraNode(f"camera_node_cam_{i}", context=context, parameter_overrides=params))
            nodes.append(camera_nodes[-1])
        executor = make_executor(context)
        for node in nodes:
            executor.add_node(node)
        last_activity, progress = time.monotonic(), None
        idle_s = max(idle_s, fusion.p["set_timeout"])
        while context.ok():
            executor.spin_once(timeout_sec=0.01)
            now = time.monotonic()
            if duration is not None and now - started >= duration:
                break
            state = (sync.sync.stats()["sets_emitted"], fusion.outputs, rpsm.outputs, len(received))
            if state != progress:  # a set still on its way through the stages keeps the session open
                progress, last_activity = state, now
            if all(c.finished for c in camera_nodes):
                last_activity = max(last_activity, max(c.loop.stopped_at for c in camera_nodes))
                if now - last_activity > idle_s:
                    break
        wall = time.monotonic() - started
        summary = {
            "rig": str(rig), "cameras": {c.p["camera"]: c.status() for c in camera_nodes},
            "poses_out": len(received), "wall_s": wall, "poses_per_s": len(received) / wall if wall > 0 else None,
            "latency_ms_median": _percentile(latencies, 50), "latency_ms_p95": _percentile(latencies, 95),
            "sync": sync.sync.stats(), "fusion_dropped": fusion.drops, "rpsm_dropped": rpsm.drops,
            "invalid": {"fusion": fusion.invalid, "rpsm": rpsm.invalid}, "source": fusion.p["source"],
            "method": rpsm.p["method"],
        }
        if recorder is not None:
            recorder.close()
            summary["recorded"] = {"bag": str(record), "messages": dict(recorder.counts)}
        return summary
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        context.try_shutdown()
