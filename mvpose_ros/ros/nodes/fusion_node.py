"""fusion_node: the 2D stage. Each synchronized set -> per-view heatmaps for the 3D stage.

Subscribes ``<cam>/sync/image_raw`` (or ``<cam>/sync/image_raw/compressed``: JPEG/PNG, decoded once in the
stage) + ``<cam>/sync/camera_info`` per camera, ``sync/sets`` (which
cameras a set holds) and, for ``source: ground_truth``, ``/human_pose_3d/ground_truth``, sampled at
each camera's own capture time (``sync/sets`` gives it; cameras that are not hardware-synchronized see
the person at slightly different times). The ground-truth source needs no pixels, so it does not
subscribe to the images at all: a set
is the cameras its ``sync/sets`` report lists, each with its camera_info (the sync node then stops
re-publishing images nobody takes, which halves the image copies of the graph). Runs the heatmap
source (``stages.heatmap_sources``: ground_truth, optionally with the seeded ``corruption`` of
``core.heatmaps.corruption``, the offline evaluation's draws; network with ``checkpoint``, on the whole
image or on person crops (``crop``: detector | tracked, ``stages.person_crops``), fused by ``network_fusion``;
blazepose: MediaPipe on each decoded image), optionally epipolar fusion (``epipolar``: sum | max |
mean), and publishes per view ``<cam>/heatmaps`` (32FC<J>), ``<cam>/heatmaps/camera_info`` (the
image camera resized to the heatmap grid) and ``<cam>/heatmaps/preview`` (rgb8, rendered only while
subscribed), then
``heatmaps/sets`` (JSON: stamp_ns, cameras) and latched ``heatmaps/status`` (JSON counters).
World poses (needed to project the ground truth) come from ``rig_file`` or ``/rig/calibration``.
Without MediaPipe, ``source: blazepose`` fails at start: one line naming the parameter and the install
command, exit code 2 (no heatmaps at all is better found at launch than as a silent graph).
``torch_threads`` (default 1, ``core.cpu_threads``) sets torch's CPU threads for the process where the stage runs
torch (network source, epipolar fusion): with torch's default (one per core) a network set on a host whose
cores other processes hold took several times as long. A ground-truth or BlazePose stage without epipolar
fusion never imports torch.
"""

from __future__ import annotations

import json
import sys

import numpy as np
from geometry_msgs.msg import PoseArray
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import String

from mvpose_ros.core.cpu_threads import set_torch_threads
from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.camera_cache import CameraCache
from mvpose_ros.ros.graph_params import FUSION_PARAMS
from mvpose_ros.ros.heatmap_msgs import HeatmapPublishers
from mvpose_ros.ros.heatmap_stage import HeatmapStage
from mvpose_ros.ros.markers import pose_array_to_numpy
from mvpose_ros.ros.node_shell import spin_main
from mvpose_ros.ros.qos import output_qos, status_qos
from mvpose_ros.ros.set_node import SetNode
from mvpose_ros.ros.sync import camera_topics

__all__ = ["FusionNode", "main"]


class FusionNode(SetNode):
    """Thin rclpy shell around the heatmap stage (``ros.heatmap_stage``); see the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("fusion_node", FUSION_PARAMS, **kwargs)
        p = self.p
        if p["source"] == "network" or p["epipolar"] != "none":  # the stages that run torch
            set_torch_threads(p["torch_threads"], "fusion_node: parameter 'torch_threads'")
        self.stage = HeatmapStage(p)
        self.motion = None
        if p["motion_compensation"]:
            from mvpose_ros.core.timing.motion_compensation import ViewMotion  # OpenCV: only where it is used

            self.motion = ViewMotion()
        images = self.stage.needs_images
        self.assemble(("image", "info") if images else ("info",), (), p["min_cameras"], () if images else ("gt",))
        self.camera_cache = CameraCache(self.stage.grid_view)
        self.outputs_pub = HeatmapPublishers(self, self.cameras, output_qos(10))
        for cam in self.cameras:
            if images:  # either transport (the sync node forwards one per camera); decoded in the stage
                self.subscribe_part(CompressedImage, cam, "image", camera_topics(cam)["sync_compressed"],
                                    output_qos(10))
                self.subscribe_part(Image, cam, "image", camera_topics(cam)["sync_image"], output_qos(10))
            self.subscribe_part(CameraInfo, cam, "info", camera_topics(cam)["sync_info"], output_qos(10))
        self.subscribe_reports("sync/sets", output_qos(10))
        if not images:
            self.subscribe_global(PoseArray, "gt", "/human_pose_3d/ground_truth", pose_array_to_numpy, output_qos(10))
        self.status_pub = self.create_publisher(String, "heatmaps/status", status_qos())
        self.create_timer(p["status_period"], self.publish_status)

    def on_set(self, entry) -> None:
        views = self.views(entry, self.camera_cache)
        if not views:
            return self.count_drop("no_cameras")
        cams, grids, infos = [v.cam for v in views], [v.derived[0] for v in views], [v.derived[1] for v in views]
        images = [(v.parts["image"], self.topics[v.cam]["image"]) for v in views] if self.stage.needs_images else None
        gt = entry.globals.get("gt")  # {cam: ground truth at its capture time} (set_node, sampled)
        gt = None if gt is None else np.stack([gt[v.cam] for v in views])
        try:
            maps = self.stage(grids, images, gt, entry.stamp_ns)
        except MvposeError as exc:
            self.invalid_input(cams[getattr(exc, "view", 0)], exc)  # the camera whose image failed
            return self.count_drop("bad_image")
        if self.motion is not None:  # views captured at their own times -> the set's time
            maps = self.motion(cams, maps, [entry.captured(c) for c in cams], entry.stamp_ns)
        self.outputs_pub.publish(entry.stamp_ns, cams, grids, infos, maps, self.p["publish_preview"])
        self.outputs += 1

    def destroy_node(self) -> None:
        """Release the detector's MediaPipe graphs, then the node."""
        stage = getattr(self, "stage", None)  # also when __init__ failed half-way (context shutdown)
        if stage is not None:
            stage.close()
        super().destroy_node()

    def publish_status(self) -> None:
        status = self.base_status() | {"sets_out": self.outputs, "source": self.p["source"],
                                       "corruption": self.p["corruption"], "corruption_seed": self.p["corruption_seed"],
                                       "crop": self.p["crop"], "seconds": dict(self.stage.seconds)}
        status |= self.stage.crop_counts()
        self.status_pub.publish(String(data=json.dumps(status)))
        self.diagnostics.update(status)


def main(args=None) -> int:
    """Run fusion_node until Ctrl-C or shutdown; returns 2 on a parameter error."""
    return spin_main(FusionNode, args, "fusion_node")


if __name__ == "__main__":
    sys.exit(main())
