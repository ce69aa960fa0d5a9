"""people_2d_node: the people graph's 2D stage. Each synchronized set -> every camera's people as keypoints.

Takes fusion_node's place when the graph follows several people. Subscribes per camera
``<cam>/sync/camera_info`` (+ ``<cam>/sync/image_raw`` or ``.../compressed`` for ``source:
blazepose_multi``), ``sync/sets`` and, for ``source: keypoints``, ``ground_truth_topic`` (default
``/humans_3d/ground_truth``: every person, blocks of J; sampled at each camera's capture time). Runs the source
(``stages.people_sources``) and publishes per camera ``<cam>/people_2d`` (PoseArray of (u, v,
confidence) blocks, layout in ``ros.people_msgs``) and ``<cam>/people_2d/camera_info`` (the image
camera), then ``people_2d/sets`` and latched ``people_2d/status`` (JSON counters). Each camera's
work is independent of the others' (a node per camera subset scales over processes): the set report
names the cameras answered and the node's ``group`` (its ``cameras``), from which people_node merges
the reports of several 2D nodes (``ros.people_reports``). ``decode_reduction`` decodes compressed images
at 1/N size (keypoints are published in full-size pixels); a camera whose image cannot be decoded is
counted invalid and left out of the set. ``max_queue_delay`` > 0: under overload every 2D node drops the same
sets (``ros.set_thinning``: a rule on the set stamp, its level shared through the set reports); a dropped
set's report names no camera and says ``skipped``, and its drop is counted ``thinned``.
"""

from __future__ import annotations

import json
import sys
import time
from collections import OrderedDict

import numpy as np
from geometry_msgs.msg import PoseArray
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import String

from mvpose_ros.core.skeleton import H36M17
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.image_codec import decode_compressed
from mvpose_ros.ros.camera_cache import CameraCache
from mvpose_ros.ros.heatmap_stage import HeatmapStage
from mvpose_ros.ros.markers import pose_array_to_numpy
from mvpose_ros.ros.node_shell import spin_main
from mvpose_ros.ros.people_msgs import PEOPLE_2D_SETS, people_2d_message, people_2d_topics
from mvpose_ros.ros.people_params import PEOPLE_2D_PARAMS, detector_args
from mvpose_ros.ros.qos import output_qos, status_qos
from mvpose_ros.ros.set_node import SetNode
from mvpose_ros.ros.set_thinning import SetThinning
from mvpose_ros.ros.sync import camera_topics, ns_to_stamp
from mvpose_ros.stages.people_sources import PeopleSource

__all__ = ["People2dNode", "decode_view", "full_size_pixels", "main"]
_J = H36M17.num_joints
#: Set reports of sync_node whose publication time is kept for the queue delay.
_PUBLISHED_KEPT = 256


class People2dNode(SetNode):
    """Thin rclpy shell around ``stages.people_sources.PeopleSource``; see the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__("people_2d_node", PEOPLE_2D_PARAMS, **kwargs)
        p = self.p
        if p["decode_reduction"] not in (1, 2, 4, 8):
            raise MvposeError(f"people_2d_node: parameter 'decode_reduction' must be 1, 2, 4 or 8, "
                              f"got {p['decode_reduction']}")
        try:
            self.source = PeopleSource(p["source"], p["noise_px"], p["missed_joint"], p["spurious"], p["seed"],
                                       detector_args(p))
        except MvposeError as exc:
            raise MvposeError(f"people_2d_node: {exc}") from exc
        images = self.source.needs_images
        self.assemble(("image", "info") if images else ("info",), (), p["min_cameras"], () if images else ("gt",))
        self.camera_cache = CameraCache()
        self.pubs = {cam: {part: self.create_publisher(kind, topic, output_qos(10)) for part, kind, topic in
                           (("people", PoseArray, people_2d_topics(cam)["people"]),
                            ("info", CameraInfo, people_2d_topics(cam)["info"]))} for cam in self.cameras}
        self.sets_pub = self.create_publisher(String, PEOPLE_2D_SETS, output_qos(10))
        for cam in self.cameras:
            if images:
                self.subscribe_part(CompressedImage, cam, "image", camera_topics(cam)["sync_compressed"],
                                    output_qos(10))
                self.subscribe_part(Image, cam, "image", camera_topics(cam)["sync_image"], output_qos(10))
            self.subscribe_part(CameraInfo, cam, "info", camera_topics(cam)["sync_info"], output_qos(10))
        self.thinning = SetThinning(p["max_queue_delay"], p["max_queued_sets"])
        self._published: OrderedDict[int, int] = OrderedDict()  # set stamp -> sync_node's publication (wall ns)
        reports = self.resolve_topic_name("sync/sets")  # noted before the set they may complete is handed out
        self.create_subscription(String, "sync/sets", lambda msg: (self._on_sync_published(msg), self._on_report(
            "sync/sets", reports, msg)), output_qos(10))
        if not images:
            self.subscribe_global(PoseArray, "gt", p["ground_truth_topic"], pose_array_to_numpy, output_qos(10))
        self.seconds, self.people_out = 0.0, 0
        if p["max_queue_delay"] > 0:
            self.create_subscription(String, PEOPLE_2D_SETS, self._on_peer_report, output_qos(10))
        self.status_pub = self.create_publisher(String, "people_2d/status", status_qos())
        self.create_timer(p["status_period"], self.publish_status)

    def _on_sync_published(self, msg: String) -> None:
        """Note when sync_node published a set (``published_ns``, its wall clock), for the queue delay."""
        if self.thinning.max_delay <= 0:
            return
        try:
            report = json.loads(msg.data)
            stamp, published = int(report["stamp_ns"]), int(report["published_ns"])
        except (ValueError, TypeError, KeyError, AttributeError):
            return  # _on_report counts a malformed report; an older sync_node sends no published_ns
        if published > 0:
            self._published[stamp] = published
            while len(self._published) > _PUBLISHED_KEPT:
                self._published.popitem(last=False)

    def _on_peer_report(self, msg: String) -> None:
        """Another 2D node's thinning level, from its set report."""
        try:
            report = json.loads(msg.data)
            group, level = tuple(report["group"]), int(report["thinning"]["level"])
            from_ns, position = int(report["thinning"]["from_ns"]), int(report["stamp_ns"])
        except (ValueError, TypeError, KeyError, AttributeError):
            return  # people_node counts malformed reports; a 2D node without thinning sends none
        if group != tuple(self.cameras):
            self.thinning.note_peer(group, level, from_ns, position, time.monotonic())

    def _keep(self, stamp_ns: int) -> bool:
        """Whether this set is worked on (``ros.set_thinning``; always when ``max_queue_delay`` is 0)."""
        published = self._published.pop(stamp_ns, None)
        delay = None if published is None else max(0.0, (time.time_ns() - published) * 1e-9)
        return self.thinning.keep(stamp_ns, delay, time.monotonic())

    def on_set(self, entry) -> None:
        if not self._keep(entry.stamp_ns):
            self._report(entry.stamp_ns, [], skipped=True)
            return self.count_drop("thinned")
        views = self.views(entry, self.camera_cache)
        if not views:
            return self.count_drop("no_cameras")
        tic = time.perf_counter()
        images, reductions = None, [1] * len(views)
        if self.source.needs_images:
            views, images, reductions = self._decoded(views)
            if not views:
                self._report(entry.stamp_ns, [])
                return self.count_drop("bad_image")
        gt = entry.globals.get("gt")  # {cam: everyone (P*J, 3) at its capture time}
        people = None if gt is None else [gt[v.cam].reshape(-1, _J, 3) for v in views]
        found = self.source([v.camera for v in views], images, people, entry.stamp_ns)
        self.seconds += time.perf_counter() - tic
        self.thinning.note_work(time.perf_counter() - tic)
        stamp = ns_to_stamp(entry.stamp_ns)
        for view, (points, confidence), r in zip(views, found, reductions):
            info = view.parts["info"]
            points = full_size_pixels(points, r)
            self.pubs[view.cam]["people"].publish(people_2d_message(points, confidence, stamp, info.header.frame_id))
            self.pubs[view.cam]["info"].publish(info)
            self.people_out += len(points)
        self._report(entry.stamp_ns, [v.cam for v in views])
        self.outputs += 1

    def _decoded(self, views: list) -> tuple[list, list, list[int]]:
        """The views whose image decodes, their RGB images and each one's size reduction (see ``decode_view``).

        A camera whose image fails is counted invalid and left out; the set goes on with the others.
        """
        kept, images, reductions = [], [], []
        for view in views:
            try:
                image, r = decode_view(view.parts["image"], self.topics[view.cam]["image"], self.p["decode_reduction"])
            except MvposeError as exc:
                self.invalid_input(view.cam, exc)
                continue
            kept.append(view)
            images.append(image)
            reductions.append(r)
        return kept, images, reductions

    def _report(self, stamp_ns: int, cameras: list[str], skipped: bool = False) -> None:
        """The set report: the cameras answered, and ``group``, every camera this node serves, so a people_node fed
        by several 2D nodes (each a camera subset) knows when a set's reports are all in (``ros.people_reports``);
        ``thinning`` tells the other 2D nodes this node's latest level and the stamp it holds from
        (``ros.set_thinning``), ``skipped`` marks a thinned set.
        """
        report = {"stamp_ns": stamp_ns, "cameras": cameras, "group": list(self.cameras),
                  "thinning": {"level": self.thinning.level, "from_ns": self.thinning.from_ns}}
        self.sets_pub.publish(String(data=json.dumps(report | ({"skipped": True} if skipped else {}))))

    def destroy_node(self) -> None:
        source = getattr(self, "source", None)
        if source is not None:
            source.close()
        super().destroy_node()

    def publish_status(self) -> None:
        status = self.base_status() | {"sets_out": self.outputs, "source": self.p["source"],
                                       "view_people_out": self.people_out, "seconds": {"source": self.seconds},
                                       "thinning": self.thinning.stats()}
        self.status_pub.publish(String(data=json.dumps(status)))
        self.diagnostics.update(status)


def decode_view(msg, topic: str, reduction: int) -> tuple[np.ndarray, int]:
    """(H, W, 3) RGB of an Image or CompressedImage and the reduction it was decoded at.

    A compressed image is decoded at 1/``reduction`` of its size (libjpeg's DCT scaling costs about that
    much less than a full decode); a raw Image is taken whole (shrinking it would add work, not save it).
    """
    if reduction > 1 and hasattr(msg, "format"):
        data = np.frombuffer(msg.data, dtype=np.uint8)
        return decode_compressed(data, msg.format, f"{topic}/compressed", reduction), reduction
    return HeatmapStage.decode(msg, topic), 1


def full_size_pixels(points: np.ndarray, reduction: int) -> np.ndarray:
    """Keypoints (..., 2) in pixels of an image decoded at 1/``reduction`` -> pixels of the full-size image.

    Pixel u of the reduced image covers full-size pixels r*u .. r*u + r - 1 (pixel centres at integers).
    """
    return points if reduction == 1 else np.asarray(points, dtype=np.float64) * reduction + 0.5 * (reduction - 1)


def main(args=None) -> int:
    """Run people_2d_node until Ctrl-C or shutdown; returns 2 on a parameter error."""
    return spin_main(People2dNode, args, "people_2d_node")


if __name__ == "__main__":
    sys.exit(main())
