"""fusion_node: the 2D stage. Each synchronized set -> per-view heatmaps for the 3D stage.

Subscribes ``<cam>/sync/image_raw`` + ``<cam>/sync/camera_info`` per camera, ``sync/sets`` (which
cameras a set holds) and, for ``source: ground_truth``, ``/human_pose_3d/ground_truth`` of the same
stamp. The ground-truth source needs no pixels, so it does not subscribe to the images at all: a set
is the cameras its ``sync/sets`` report lists, each with its camera_info (the sync node then stops
re-publishing images nobody takes, which halves the image copies of the graph). Runs the heatmap
source (``core.heatmap_sources``: ground_truth, optionally with the seeded ``corruption`` of
``core.heatmap_corruption``, the offline evaluation's draws; network with ``checkpoint``;
blazepose: MediaPipe on each decoded image), optionally epipolar fusion (``epipolar``: sum | max |
mean), and publishes per view ``<cam>/heatmaps`` (32FC<J>), ``<cam>/heatmaps/camera_info`` (the
image camera resized to the heatmap grid) and ``<cam>/heatmaps/preview`` (rgb8, rendered only while
subscribed), then
``heatmaps/sets`` (JSON: stamp_ns, cameras) and latched ``heatmaps/status`` (JSON counters).
World poses (needed to project the ground truth) come from ``rig_file`` or ``/rig/calibration``.
Without MediaPipe, ``source: blazepose`` fails at start: one line naming the parameter and the install
command, exit code 2 (no heatmaps at all is better found at launch than as a silent graph).
"""

from __future__ import annotations

import json
import sys
import time
from functools import partial

from geometry_msgs.msg import PoseArray
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.camera_cache import CameraCache
from mvpose_ros.ros.convert import camera_to_camera_info, image_to_array
from mvpose_ros.ros.graph_params import FUSION_PARAMS
from mvpose_ros.ros.heatmap_msgs import HeatmapPublishers
from mvpose_ros.ros.markers import pose_array_to_numpy
from mvpose_ros.ros.node_shell import GraphNode, spin_main
from mvpose_ros.ros.qos import output_qos, status_qos
from mvpose_ros.ros.stamp_sets import StampAssembler, parse_set_report
from mvpose_ros.ros.sync import camera_topics, check_camera_info, stamp_ns
from mvpose_ros.stages.heatmap_sources import EpipolarFuser, SetHeatmapSource, image_rgb8

__all__ = ["FusionNode", "main"]


class FusionNode(GraphNode):
    """Thin rclpy shell around the heatmap sources; see the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("fusion_node", FUSION_PARAMS, **kwargs)
        p = self.p
        try:
            self.source = SetHeatmapSource(p["source"], (p["heatmap_width"], p["heatmap_height"]), p["sigma"],
                                           p["checkpoint"], (p["input_width"], p["input_height"]), p["corruption"],
                                           p["corruption_seed"], p["min_confidence"])
        except MvposeError as exc:
            raise MvposeError(f"fusion_node: {exc}") from exc
        needs_gt = () if self.source.needs_images else ("gt",)
        self.parts = ("image", "info") if self.source.needs_images else ("info",)
        self.sets = StampAssembler(self.cameras, self.parts, needs_gt, p["set_timeout"], p["camera_timeout"],
                                   p["min_cameras"])
        self.fuse = EpipolarFuser(p["epipolar"]) if p["epipolar"] != "none" else None
        self.seconds = {"source": 0.0, "epipolar": 0.0}  # summed over published sets, for the status
        self.camera_cache = CameraCache(self._grid_view)
        self.outputs_pub = HeatmapPublishers(self, self.cameras, output_qos(10))
        for cam in self.cameras:
            names = camera_topics(cam)
            if "image" in self.parts:
                self.create_subscription(Image, names["sync_image"], partial(self._on_part, cam, "image"),
                                         output_qos(10))
            self.create_subscription(CameraInfo, names["sync_info"], partial(self._on_part, cam, "info"),
                                     output_qos(10))
        self.create_subscription(String, "sync/sets", self._on_report, output_qos(10))
        if needs_gt:
            self.create_subscription(PoseArray, "/human_pose_3d/ground_truth", self._on_gt, output_qos(10))
        self.status_pub = self.create_publisher(String, "heatmaps/status", status_qos())
        self.create_timer(min(0.05, p["set_timeout"] / 2), lambda: self._run(self.sets.poll(time.monotonic())))
        self.create_timer(p["status_period"], self.publish_status)

    def _on_part(self, cam: str, part: str, msg) -> None:
        if part == "info":
            try:
                check_camera_info(msg, self.resolve_topic_name(camera_topics(cam)["sync_info"]))
            except MvposeError as exc:
                return self.invalid_input(cam, exc)
        self._run(self.sets.add(stamp_ns(msg), cam, part, msg, time.monotonic()))

    def _on_report(self, msg: String) -> None:
        try:
            stamp, cameras = parse_set_report(msg.data, self.resolve_topic_name("sync/sets"))
        except MvposeError as exc:
            return self.invalid_input("sync/sets", exc)
        self._run(self.sets.expect(stamp, cameras, time.monotonic()))

    def _on_gt(self, msg: PoseArray) -> None:
        self._run(self.sets.add(stamp_ns(msg), None, "gt", pose_array_to_numpy(msg), time.monotonic()))

    def _grid_view(self, camera) -> tuple:
        """(the camera of the heatmap grid the source draws on, its CameraInfo) for an image camera.

        The CameraInfo is built once and only restamped per set (publish serializes it at once).
        """
        grid = self.source.grid_camera(camera)
        return grid, camera_to_camera_info(grid)

    def _grid_cameras(self, entry) -> tuple[list[str], list, list]:
        cams, grids, infos = [], [], []
        for cam in (c for c in self.cameras if c in entry.whole(self.parts)):
            info = entry.cameras[cam]["info"]
            pose = self.rig.pose_for(info.header.frame_id, cam)
            if pose is None:
                self.invalid_input(cam, MvposeError(f"{cam}: no rig camera has frame_id '{info.header.frame_id}'"))
                continue
            grid, grid_info = self.camera_cache.camera(cam, info, pose, cam)[1]
            cams.append(cam)
            grids.append(grid)
            infos.append(grid_info)
        return cams, grids, infos

    def _run(self, entries) -> None:
        for entry in self.with_rig(entries):
            cams, grids, infos = self._grid_cameras(entry)
            if not cams:
                self.count_drop("no_cameras")
                continue
            tic = time.perf_counter()
            try:
                maps = self._source(entry, cams, grids)
            except MvposeError as exc:
                self.invalid_input(cams[0], exc)
                self.count_drop("bad_image")
                continue
            toc = time.perf_counter()
            maps = self.fuse(maps, grids) if self.fuse is not None else maps
            self.seconds["source"] += toc - tic
            self.seconds["epipolar"] += time.perf_counter() - toc
            self.outputs_pub.publish(entry.stamp_ns, cams, grids, infos, maps, self.p["publish_preview"])
            self.outputs += 1

    def _source(self, entry, cams: list[str], grids: list):
        """(V, J, h, w) heatmaps of one set from the configured source."""
        images = None
        if self.source.needs_images:
            images = []
            for cam in cams:
                msg = entry.cameras[cam]["image"]
                topic = self.resolve_topic_name(camera_topics(cam)["sync_image"])
                images.append(image_rgb8(image_to_array(msg, topic), msg.encoding, topic))
        return self.source(grids, images, entry.globals.get("gt"), entry.stamp_ns)

    def destroy_node(self) -> None:
        """Release the detector's MediaPipe graphs, then the node."""
        source = getattr(self, "source", None)  # also when __init__ failed half-way (context shutdown)
        if source is not None:
            source.close()
        super().destroy_node()

    def publish_status(self) -> None:
        status = self.base_status() | {"sets_out": self.outputs, "source": self.p["source"],
                                       "corruption": self.p["corruption"], "corruption_seed": self.p["corruption_seed"],
                                       "seconds": dict(self.seconds)}
        self.status_pub.publish(String(data=json.dumps(status)))


def main(args=None) -> int:
    """Run fusion_node until Ctrl-C or shutdown; returns 2 on a parameter error."""
    return spin_main(FusionNode, args, "fusion_node")


if __name__ == "__main__":
    sys.exit(main())
