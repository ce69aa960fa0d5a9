"""The whole graph in one process: replay -> sync -> fusion -> rpsm (-> eval), one executor.

``run_graph`` plays a bag as fast as the graph keeps up without dropping sets: replay_node keeps at
most ``max_in_flight`` frames out without a pose back. Every node reads its section of the parameter
file (``config/graph.yaml``); the cameras come from the bag (``/cam_<i>/image_raw`` or its
``/compressed``), the rig from its latched ``/rig/calibration``. Latency of a frame = receipt of its
``/human_pose_3d`` minus replay's publication of its first image (both monotonic, same process). With
``record`` every topic the graph nodes publish goes into a new bag (``recorder``) except the images
(``record_images`` adds the synchronized ones), with the played bag's latched ``/rig/calibration`` and
``/tf_static`` and its small topics (2D / 3D ground truth, metadata), so ``mvpose quality`` needs
nothing else. A fusion_node source that reads pixels (network, blazepose; people_2d_node's blazepose_multi)
takes seconds per set on a CPU: replay then waits ``SLOW_SET_TIMEOUT`` for each pose (``in_flight_timeout``,
unless the parameter file sets it) instead of 2 s, past which it would count the set lost and the run would end
before the first pose.

A parameter file with a ``people_node`` section and none for fusion_node or rpsm_node (e.g.
``config/graph_keypoints.yaml``) runs the people graph instead: people_2d_node and
people_node take fusion_node's and rpsm_node's places (``fusion_*`` / ``rpsm_*`` counters of the
summary are then theirs), and a bag with ground truth is scored per person (``ros.people_eval``:
``persons_gt``, ``persons_mpjpe_mm``, ``id_switches``, ``missed_person_frames``, ``false_person_frames``;
``mpjpe_mm`` over matched people).
"""

from __future__ import annotations

import re
import time
from bisect import bisect_left
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.parameter import Parameter

from mvpose_ros.core.cpu_threads import set_torch_threads
from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.bag_play import BagMessages, camera_image_topic, recorded_qos
from mvpose_ros.ros.graph_choice import people_graph
from mvpose_ros.ros.graph_params import EVAL_PARAMS, FUSION_PARAMS, REPLAY_PARAMS, RPSM_PARAMS
from mvpose_ros.ros.heap import keep_freed_memory
from mvpose_ros.ros.node_shell import make_executor
from mvpose_ros.ros.params import load_params_file, validate_all
from mvpose_ros.ros.people_params import PEOPLE_2D_PARAMS, PEOPLE_PARAMS
from mvpose_ros.ros.qos import output_qos, status_qos
from mvpose_ros.ros.sync import SYNC_PARAMS, stamp_ns

__all__ = ["SLOW_SET_TIMEOUT", "bag_cameras", "node_overrides", "output_topics", "recorded_inputs", "replay_timeout",
           "run_graph"]

_CAMERA_TOPIC = re.compile(r"^/(cam_\d+)/image_raw(/compressed)?$")
#: Topics of the played bag a recording keeps (besides the graph's outputs): the rig and the small ones.
_KEPT_INPUT = re.compile(r"^(/rig/calibration|/tf_static|/dataset/metadata|/human_pose_3d/ground_truth|"
                         r"/cam_\d+/keypoints_2d_gt|/humans_3d/ground_truth|/cam_\d+/people_2d_gt)$")
_SPECS = {"replay_node": REPLAY_PARAMS, "sync_node": SYNC_PARAMS, "fusion_node": FUSION_PARAMS,
          "rpsm_node": RPSM_PARAMS, "eval_node": EVAL_PARAMS, "people_2d_node": PEOPLE_2D_PARAMS,
          "people_node": PEOPLE_PARAMS}
#: How long replay waits for the pose of a frame of a pixel-reading 2D source before counting it lost (s): the
#: shipped network on 4 views at 128 px took 6-10 s per set on the 2 shared CPU cores at load 8 (2 s lost them all).
SLOW_SET_TIMEOUT = 120.0


def bag_cameras(topics) -> list[str]:
    """Camera namespaces of a bag in index order, from its ``/cam_<i>/image_raw`` (or ``/compressed``) topics."""
    cams = {m.group(1) for m in map(_CAMERA_TOPIC.match, topics) if m}
    return sorted(cams, key=lambda c: int(c.split("_")[1]))


def _flatten(values: dict, prefix: str = "") -> dict:
    """Nested parameter mappings as ROS names them: ``{a: {b: 1}}`` -> ``{"a.b": 1}``."""
    out = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        out.update(_flatten(value, f"{name}.") if isinstance(value, dict) else {name: value})
    return out


def node_overrides(config: str | Path | None, node: str, extra: dict) -> list[Parameter]:
    """Validated parameters of ``node``: its section of ``config`` updated by ``extra``, as rclpy Parameters."""
    values = _flatten(load_params_file(config, node)) if config else {}
    values.update(extra)
    checked = validate_all(_SPECS[node], values, node)
    return [Parameter(k, value=v) for k, v in checked.items() if k in values and v != []]


def replay_timeout(config: str | Path | None, slow_source: bool) -> dict:
    """replay_node's ``in_flight_timeout`` override for this run: ``SLOW_SET_TIMEOUT`` for a slow 2D source,
    none when the source is fast or the parameter file sets its own.
    """
    if not slow_source or (config and "in_flight_timeout" in load_params_file(config, "replay_node")):
        return {}
    return {"in_flight_timeout": SLOW_SET_TIMEOUT}


def output_topics(cameras, images: bool = True) -> list[tuple[str, str, object]]:
    """(topic, msgtype, qos) of everything the graph nodes publish; ``images=False`` leaves out the
    synchronized camera images (raw and compressed), the bulk of a recording.
    """
    out = [("/sync/sets", "std_msgs/msg/String", output_qos(50)), ("/sync/status", "std_msgs/msg/String", status_qos()),
           ("/heatmaps/sets", "std_msgs/msg/String", output_qos(50)),
           ("/heatmaps/status", "std_msgs/msg/String", status_qos()),
           ("/human_pose_3d", "geometry_msgs/msg/PoseArray", output_qos(50)),
           ("/human_pose_3d/markers", "visualization_msgs/msg/MarkerArray", output_qos(50)),
           ("/human_pose_3d/confidence", "std_msgs/msg/Float32MultiArray", output_qos(50)),
           ("/human_pose_3d/status", "std_msgs/msg/String", status_qos()),
           ("/eval/status", "std_msgs/msg/String", status_qos())]
    out += [(topic, msgtype, output_qos(50)) for topic, msgtype in _PEOPLE_OUTPUTS]
    for cam in cameras:
        out += [(f"/{cam}/people_2d", "geometry_msgs/msg/PoseArray", output_qos(50)),
                (f"/{cam}/people_2d/camera_info", "sensor_msgs/msg/CameraInfo", output_qos(50))]
        if images:
            out += [(f"/{cam}/sync/image_raw", "sensor_msgs/msg/Image", output_qos(50)),
                    (f"/{cam}/sync/image_raw/compressed", "sensor_msgs/msg/CompressedImage", output_qos(50))]
        out += [(f"/{cam}/sync/camera_info", "sensor_msgs/msg/CameraInfo", output_qos(50)),
                (f"/{cam}/heatmaps", "sensor_msgs/msg/Image", output_qos(50)),
                (f"/{cam}/heatmaps/camera_info", "sensor_msgs/msg/CameraInfo", output_qos(50)),
                (f"/{cam}/heatmaps/preview", "sensor_msgs/msg/Image", output_qos(50))]
    return out


_PEOPLE_OUTPUTS = (("/people_2d/sets", "std_msgs/msg/String"), ("/humans_3d/poses", "geometry_msgs/msg/PoseArray"),
                   ("/humans_3d/ids", "std_msgs/msg/Int32MultiArray"),
                   ("/humans_3d/std", "std_msgs/msg/Float32MultiArray"),
                   ("/humans_3d/detections", "std_msgs/msg/Int32MultiArray"),
                   ("/humans_3d/markers", "visualization_msgs/msg/MarkerArray"))


def recorded_inputs(topics: dict[str, tuple[str, list]]) -> list[tuple[str, str, object]]:
    """(topic, msgtype, qos) of the played bag's topics a recording keeps: ``/rig/calibration`` and
    ``/tf_static`` (latched, as recorded) and the small ground-truth and metadata topics.
    """
    return [(topic, msgtype, recorded_qos(profiles)) for topic, (msgtype, profiles) in sorted(topics.items())
            if _KEPT_INPUT.match(topic)]


def frame_latencies_ms(received: dict[int, float], sent: dict[int, float], within_ns: int = 500_000_000) -> list[float]:
    """Per pose, its receipt minus the play time of its frame: the first frame stamp at or after the pose's.

    A set is stamped with its earliest capture, which for cameras off each other's clock may come before the
    frame topic's stamp of that set (by less than half a frame period: ``within_ns`` bounds the search).
    """
    stamps = sorted(sent)
    out = []
    for stamp, when in received.items():
        k = bisect_left(stamps, stamp)
        if k < len(stamps) and stamps[k] - stamp <= within_ns:
            out.append((when - sent[stamps[k]]) * 1000)
    return out


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def run_graph(config: str | Path | None, bag: str | Path, record: str | Path | None = None,
              max_in_flight: int = 2, domain_id: int | None = None, record_images: bool = False,
              torch_threads: int | None = None) -> dict:
    """Play ``bag`` through the graph in this process; return the run's summary (see ``mvpose run``).

    ``torch_threads`` (None: the parameter file's) overrides fusion_node's and rpsm_node's and is set for the
    process (the people graph's nodes have no such parameter).

    Raises MvposeError for a bad bag, parameter file or output path.
    """
    from mvpose_ros.ros.nodes.eval_node import EvalNode
    from mvpose_ros.ros.nodes.fusion_node import FusionNode
    from mvpose_ros.ros.nodes.people_2d_node import People2dNode
    from mvpose_ros.ros.nodes.people_node import PeopleNode
    from mvpose_ros.ros.nodes.replay_node import ReplayNode
    from mvpose_ros.ros.nodes.rpsm_node import RpsmNode
    from mvpose_ros.ros.nodes.sync_node import SyncNode
    from mvpose_ros.ros.recorder import BagRecorder

    probe = BagMessages(bag)
    topics = dict(probe.topics)
    probe.close()
    cameras = bag_cameras(topics)
    if not cameras:
        raise MvposeError(f"bag '{bag}' has no /cam_<i>/image_raw or /cam_<i>/image_raw/compressed topics")
    has_gt = "/human_pose_3d/ground_truth" in topics
    people = people_graph(config)
    cams = {"cameras": cameras}
    threads = {} if torch_threads is None else {"torch_threads": torch_threads}
    if threads:
        set_torch_threads(torch_threads)
    keep_freed_memory()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    nodes, received, started = [], {}, time.monotonic()
    try:
        def make(cls, node, extra):
            nodes.append(cls(context=context, parameter_overrides=node_overrides(config, node, extra)))
            return nodes[-1]

        recorder = None
        if record is not None:
            recorder = BagRecorder(record, output_topics(cameras, record_images) + recorded_inputs(topics),
                                   context=context)
            nodes.append(recorder)
        sync = make(SyncNode, "sync_node", cams | {"input_qos": "reliable"})
        people_gt = "/humans_3d/ground_truth" if "/humans_3d/ground_truth" in topics else None
        people_gt = people_gt or ("/human_pose_3d/ground_truth" if has_gt else None)
        if people:
            fusion = make(People2dNode, "people_2d_node", cams | {"rig_file": ""} | (
                {"ground_truth_topic": people_gt} if people_gt else {}))
            rpsm = make(PeopleNode, "people_node", cams | {"rig_file": ""})
        else:
            fusion = make(FusionNode, "fusion_node", cams | {"rig_file": ""} | threads)
            rpsm = make(RpsmNode, "rpsm_node", cams | {"rig_file": ""} | threads)
        evaluator = make(EvalNode, "eval_node", {}) if has_gt and not people else None
        listener = rclpy.create_node("pose_listener", context=context)
        nodes.append(listener)
        if people:
            from mvpose_ros.ros.people_eval import PeopleListener

            scorer = PeopleListener(listener, people_gt, output_qos(50))
        listener.create_subscription(PoseArray, "/human_pose_3d",
                                     lambda m: received.setdefault(stamp_ns(m), time.monotonic()), output_qos(50))
        waits = [t for c in cameras for t in (camera_image_topic(topics, c), f"/{c}/camera_info")]
        waits += ["/rig/calibration=2"]
        if people:
            gt_readers = 1 + (not fusion.source.needs_images)
            waits += [f"{people_gt}={gt_readers}"] if people_gt else []
        elif has_gt:
            waits += ["/human_pose_3d/ground_truth=2"]
        # network / blazepose (blazepose_multi for people): seconds per set on a loaded CPU; with 2 s a people graph
        # on the real clip had 18 of 20 frames counted lost in flight (bench/results/people_timeout.json)
        slow = (fusion.source if people else fusion.stage).needs_images
        replay = make(ReplayNode, "replay_node", {"bag": str(bag), "rate": 0.0, "loop": False,
                                                  "max_in_flight": max_in_flight, "start_delay": 0.3,
                                                  "frame_topic": camera_image_topic(topics, cameras[0]),
                                                  "wait_subscribers": ",".join(waits)} | replay_timeout(config, slow))
        executor = make_executor(context)
        for node in nodes:
            executor.add_node(node)
        last_pose = time.monotonic()
        while context.ok():
            executor.spin_once(timeout_sec=0.01)
            if received and max(received.values()) > last_pose:
                last_pose = max(received.values())
            if replay.finished and (not replay.window or time.monotonic() - last_pose > 2 * rpsm.p["set_timeout"]
                                    + replay.p["in_flight_timeout"]):
                end = time.monotonic() + 0.2
                while time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.01)
                break
        wall = time.monotonic() - started
        latencies = frame_latencies_ms(received, replay.window.sent)
        summary = {
            "bag": str(bag), "cameras": cameras, "frames_in": replay.counts["frames"], "poses_out": len(received),
            "sets_dropped": replay.counts["frames"] - len(received), "frames_lost_in_flight": replay.window.lost,
            "in_flight_timeout_s": replay.p["in_flight_timeout"],
            "latency_ms_median": _percentile(latencies, 50), "latency_ms_p95": _percentile(latencies, 95),
            "wall_s": wall, "poses_per_s": len(received) / wall if wall > 0 else None,
            "sync": sync.sync.stats(), "fusion_dropped": fusion.drops, "rpsm_dropped": rpsm.drops,
            "invalid": {"fusion": fusion.invalid, "rpsm": rpsm.invalid}, "method": rpsm.p["method"],
        }
        if evaluator is not None:
            report = evaluator.report()
            summary |= {"mpjpe_mm": report["mpjpe_mm"], "eval": report}
        if people:
            summary |= {"stages": ["people_2d_node", "people_node"], "people": scorer.summary(),
                        "people_2d_source": fusion.p["source"]}
            summary |= {k: summary["people"][k] for k in ("persons_gt", "persons_mpjpe_mm", "mpjpe_mm", "id_switches",
                                                          "missed_person_frames", "false_person_frames")
                        if k in summary["people"]}
        if recorder is not None:
            recorder.close()
            summary["recorded"] = {"bag": str(record), "messages": dict(recorder.counts),
                                   "skipped_topics": sorted(recorder.skipped)}
        return summary
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        context.try_shutdown()
