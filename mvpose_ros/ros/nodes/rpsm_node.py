"""rpsm_node: the 3D stage. Heatmaps of all views of a set -> /human_pose_3d (+ markers, confidence).

Subscribes, per camera of parameter ``cameras``, ``<cam>/heatmaps`` (Image 32FC<J>, J = 17, H36M order)
and ``<cam>/heatmaps/camera_info`` (the heatmap grid's camera, same stamp), plus ``heatmaps/sets``
(which cameras a set holds). Sets are matched by exact stamp (``StampAssembler``); a camera silent
for ``camera_timeout`` s is not waited for and is listed as 'degraded'. World poses come from
``rig_file`` or the latched ``/rig/calibration`` (``RigSource``), matched by CameraInfo frame_id.
Publishes ``/human_pose_3d`` PoseArray, ``/human_pose_3d/markers`` MarkerArray,
``/human_pose_3d/confidence`` and ``/human_pose_3d/std`` (each joint's per-axis standard deviation, metres,
in the confidence's layout; formats: ``mvpose_ros.ros.markers``), all with the capture stamp, and
``/human_pose_3d/status`` (latched JSON counters); the markers are built only while somebody
subscribes to them. Cameras are rebuilt from CameraInfo only when it changes (``CameraCache``).
The RPSM's numba kernels load from numba's cache before it subscribes; with a cold cache a child process
compiles them while the numpy path answers the sets (``core.pose3d.kernel_warmup``; the status' ``kernels``).
Bad heatmaps (NaN/Inf, wrong shape) are logged naming their topic, counted in ``invalid`` and left
out of their set.
"""

from __future__ import annotations

import json
import sys

import numpy as np
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from mvpose_ros.core.pose3d.estimate import estimate_pose_std
from mvpose_ros.core.pose3d.limb_online import LimbTracker
from mvpose_ros.core.pose3d.limb_priors import LimbPriors
from mvpose_ros.ros.camera_cache import CameraCache
from mvpose_ros.ros.graph_params import RPSM_PARAMS, node_rpsm_config
from mvpose_ros.ros.heatmap_msgs import SETS_TOPIC, heatmap_topics, image_to_heatmaps
from mvpose_ros.ros.kernel_start import start_kernels
from mvpose_ros.ros.markers import PosePublishers
from mvpose_ros.ros.node_shell import spin_main
from mvpose_ros.ros.qos import output_qos, status_qos
from mvpose_ros.ros.set_node import SetNode
from mvpose_ros.ros.set_views import view_drop_reason

__all__ = ["RpsmNode", "main"]


class RpsmNode(SetNode):
    """Thin rclpy shell around ``core.pose3d.estimate.estimate_pose_std``; see the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("rpsm_node", RPSM_PARAMS, **kwargs)
        p = self.p
        self.config = node_rpsm_config(p, wait_kernels=False)
        self.kernels = start_kernels(self, self.config, p["method"])
        self.priors = LimbPriors.load(p["limb_priors"]) if p["limb_priors"] else LimbPriors.default()
        self.limbs = LimbTracker(self.priors)  # the person's own limb lengths, online over the sets
        self.assemble(("maps", "info"), (), p["min_views"])
        self.camera_cache = CameraCache()
        for cam in self.cameras:
            self.subscribe_part(Image, cam, "maps", heatmap_topics(cam)["maps"], output_qos(10))
            self.subscribe_part(CameraInfo, cam, "info", heatmap_topics(cam)["info"], output_qos(10))
        self.subscribe_reports(SETS_TOPIC, output_qos(10))
        self.pose_pubs = PosePublishers(self, p["world_frame"], output_qos(10))
        self.status_pub = self.create_publisher(String, "/human_pose_3d/status", status_qos())
        self.create_timer(p["status_period"], self.publish_status)

    def _heatmaps(self, cam: str, parts: dict) -> np.ndarray:
        """(J, h, w) maps of one view, checked against its grid's camera_info."""
        info = parts["info"]
        return image_to_heatmaps(parts["maps"], self.topics[cam]["maps"], 17, (info.width, info.height))

    def on_set(self, entry) -> None:
        views = self.views(entry, self.camera_cache, self._heatmaps)
        reason = view_drop_reason([v.value.shape for v in views], self.p["min_views"])
        if reason is not None:
            return self.count_drop(reason)
        pose = estimate_pose_std(np.stack([v.value for v in views]), self.camera_cache.rig([v.camera for v in views]),
                                 self.p["method"], self.config, self.priors, tracker=self.limbs)
        self.pose_pubs.publish(pose.joints, pose.confidence, entry.stamp_ns, pose.std)
        self.outputs += 1

    def publish_status(self) -> None:
        status = self.base_status() | {"poses_out": self.outputs, "method": self.p["method"],
                                       "kernels": self.kernels.summary()}
        self.status_pub.publish(String(data=json.dumps(status)))
        self.diagnostics.update(status)

    def destroy_node(self) -> None:
        if getattr(self, "kernels", None) is not None:  # absent where the constructor failed
            self.kernels.close()
        super().destroy_node()


def main(args=None) -> int:
    """Run rpsm_node until Ctrl-C or shutdown; returns 2 on a parameter error."""
    return spin_main(RpsmNode, args, "rpsm_node")


if __name__ == "__main__":
    sys.exit(main())
