"""rpsm_node: the 3D stage. Heatmaps of all views of a set -> /human_pose_3d (+ markers, confidence).

Subscribes, per camera of parameter ``cameras``, ``<cam>/heatmaps`` (Image 32FC<J>, J = 17, H36M order)
and ``<cam>/heatmaps/camera_info`` (the heatmap grid's camera, same stamp), plus ``heatmaps/sets``
(which cameras a set holds). Sets are matched by exact stamp (``StampAssembler``); a camera silent
for ``camera_timeout`` s is not waited for and is listed as 'degraded'. World poses come from
``rig_file`` or the latched ``/rig/calibration`` (``RigSource``), matched by CameraInfo frame_id.
Publishes ``/human_pose_3d`` PoseArray, ``/human_pose_3d/markers`` MarkerArray and
``/human_pose_3d/confidence`` (formats: ``mvpose_ros.ros.markers``), all with the capture stamp, and
``/human_pose_3d/status`` (latched JSON counters); the markers are built only while somebody
subscribes to them. Cameras are rebuilt from CameraInfo only when it changes (``CameraCache``).
Bad heatmaps (NaN/Inf, wrong shape) are logged naming their topic, counted in ``invalid`` and left
out of their set.
"""

from __future__ import annotations

import json
import sys
import time
from functools import partial

import numpy as np
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from mvpose_ros.core.pose3d.estimate import estimate_pose
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.camera_cache import CameraCache
from mvpose_ros.ros.graph_params import RPSM_PARAMS, rpsm_config
from mvpose_ros.ros.heatmap_msgs import SETS_TOPIC, heatmap_topics, image_to_heatmaps
from mvpose_ros.ros.markers import PosePublishers
from mvpose_ros.ros.node_shell import GraphNode, spin_main
from mvpose_ros.ros.qos import output_qos, status_qos
from mvpose_ros.ros.stamp_sets import StampAssembler, parse_set_report
from mvpose_ros.ros.sync import check_camera_info, stamp_ns

__all__ = ["RpsmNode", "main"]


class RpsmNode(GraphNode):
    """Thin rclpy shell around ``core.heatmap_pose.estimate_pose``; see the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("rpsm_node", RPSM_PARAMS, **kwargs)
        p = self.p
        self.config = rpsm_config(p)
        self.priors = LimbPriors.load(p["limb_priors"]) if p["limb_priors"] else LimbPriors.default()
        self.sets = StampAssembler(self.cameras, ("maps", "info"), (), p["set_timeout"], p["camera_timeout"],
                                   p["min_views"])
        self.camera_cache = CameraCache()
        for cam in self.cameras:
            names = heatmap_topics(cam)
            for kind, part in ((Image, "maps"), (CameraInfo, "info")):
                topic = self.resolve_topic_name(names[part])
                self.create_subscription(kind, names[part], partial(self._on_part, cam, part, topic), output_qos(10))
        self.create_subscription(String, SETS_TOPIC, self._on_report, output_qos(10))
        self.pose_pubs = PosePublishers(self, p["world_frame"], output_qos(10))
        self.status_pub = self.create_publisher(String, "/human_pose_3d/status", status_qos())
        self.create_timer(min(0.05, p["set_timeout"] / 2), lambda: self._estimate(self.sets.poll(time.monotonic())))
        self.create_timer(p["status_period"], self.publish_status)

    def _on_part(self, cam: str, part: str, topic: str, msg) -> None:
        try:
            check_camera_info(msg, topic) if part == "info" else None
        except MvposeError as exc:
            return self.invalid_input(cam, exc)
        self._estimate(self.sets.add(stamp_ns(msg), cam, part, (topic, msg), time.monotonic()))

    def _on_report(self, msg: String) -> None:
        try:
            stamp, cameras = parse_set_report(msg.data, self.resolve_topic_name(SETS_TOPIC))
        except MvposeError as exc:
            return self.invalid_input(SETS_TOPIC, exc)
        self._estimate(self.sets.expect(stamp, cameras, time.monotonic()))

    def _views(self, entry) -> tuple[list, list]:
        maps, cameras = [], []
        for cam in self.cameras:
            if cam in entry.whole(("maps", "info")):
                (topic, image), (info_topic, info) = entry.cameras[cam]["maps"], entry.cameras[cam]["info"]
                pose = self.rig.pose_for(info.header.frame_id, cam)
                try:
                    if pose is None:
                        raise MvposeError(f"{info_topic}: no rig camera has frame_id '{info.header.frame_id}'")
                    maps.append(image_to_heatmaps(image, topic, 17, (info.width, info.height)))
                    cameras.append(self.camera_cache.camera(cam, info, pose, info_topic)[0])
                except MvposeError as exc:
                    self.invalid_input(cam, exc)
        return maps, cameras

    def _estimate(self, entries) -> None:
        for entry in self.with_rig(entries):
            maps, cameras = self._views(entry)
            if len(maps) < self.p["min_views"] or len({m.shape for m in maps}) != 1:
                self.count_drop("too_few_views" if len(maps) < self.p["min_views"] else "grid_sizes_differ")
                continue
            joints, confidence = estimate_pose(np.stack(maps), self.camera_cache.rig(cameras), self.p["method"],
                                               self.config, self.priors)
            self.pose_pubs.publish(joints, confidence, entry.stamp_ns)
            self.outputs += 1

    def publish_status(self) -> None:
        status = self.base_status() | {"poses_out": self.outputs, "method": self.p["method"]}
        self.status_pub.publish(String(data=json.dumps(status)))


def main(args=None) -> int:
    """Run rpsm_node until Ctrl-C or shutdown; returns 2 on a parameter error."""
    return spin_main(RpsmNode, args, "rpsm_node")


if __name__ == "__main__":
    sys.exit(main())
