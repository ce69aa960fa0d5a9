"""sync_node: approximate-time synchronization of N cameras (Image + CameraInfo each).

Subscribes ``<cam>/image_raw`` + ``<cam>/camera_info`` for every entry of parameter ``cameras``. Each
synchronized set is re-published per camera on ``<cam>/sync/image_raw`` + ``<cam>/sync/camera_info``
under ONE shared stamp: the earliest capture stamp of the set (so latency measured from it is the
age of the oldest image). The original capture stamps, the skew and the cameras left out go on
``sync/sets`` (std_msgs/String JSON, one per set); counters on ``sync/status`` (JSON, latched, every
``status_period`` s: sets emitted/dropped, per-camera drops and invalid messages, last skew, and the
'degraded' cameras silent for more than ``camera_timeout`` s). Bad messages are logged
naming their topic, counted, and skipped; an Image whose size disagrees with its CameraInfo is left
out of its set (counted invalid). Images travel as serialized bytes (``ros.image_cdr``): their header
fields are read and checked, only the stamp is rewritten, the pixels are never deserialized, and an
image nobody subscribes to is not re-published (as image_transport publishers do).
"""

from __future__ import annotations

import json
import sys
import time
from functools import partial

from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.image_cdr import parse_image, restamp
from mvpose_ros.ros.node_shell import spin_main
from mvpose_ros.ros.params import declare_parameters, reject_invalid_updates
from mvpose_ros.ros.qos import input_qos, output_qos, status_qos
from mvpose_ros.ros.sync import (
    SYNC_PARAMS,
    CameraSynchronizer,
    SyncSet,
    camera_topics,
    check_camera_info,
    ns_to_stamp,
    set_report,
    stamp_ns,
    without_size_mismatches,
)

__all__ = ["SyncNode", "main"]


class SyncNode(Node):
    """Thin rclpy shell around CameraSynchronizer; see the module docstring for topics."""

    def __init__(self, **kwargs) -> None:
        super().__init__("sync_node", **kwargs)
        p = declare_parameters(self, SYNC_PARAMS)
        self.cameras = tuple(p["cameras"])
        topics = {cam: camera_topics(cam) for cam in self.cameras}
        self.sync = CameraSynchronizer(self.cameras, p["slop"], p["queue_size"], p["min_cameras"] or None,
                                       p["camera_timeout"], p["jump_back"])
        reject_invalid_updates(self, SYNC_PARAMS, self._on_params)
        self.invalid = {cam: 0 for cam in self.cameras}
        self.size_drops = 0  # sets left with no camera whose image and camera_info sizes agree
        self.outputs = {}
        qos_in, qos_out = input_qos(p["input_qos"], p["queue_size"]), output_qos(p["queue_size"])
        for cam, names in topics.items():
            for kind, name in ((Image, names["image"]), (CameraInfo, names["info"])):
                topic = self.resolve_topic_name(name)
                self.create_subscription(kind, name, partial(self._on_msg, cam, topic), qos_in, raw=kind is Image)
            self.outputs[cam] = (self.create_publisher(Image, names["sync_image"], qos_out),
                                 self.create_publisher(CameraInfo, names["sync_info"], qos_out))
        self.set_pub = self.create_publisher(String, "sync/sets", qos_out)
        self.status_pub = self.create_publisher(String, "sync/status", status_qos())
        self.sync.register_callback(self._publish_set)
        self.create_timer(min(0.1, p["camera_timeout"] / 4), lambda: self.sync.poll(time.monotonic()))
        self.create_timer(p["status_period"], self.publish_status)

    def _on_params(self, changed: dict) -> None:
        if "slop" in changed:
            self.sync.set_slop(changed["slop"])

    def _on_msg(self, cam: str, topic: str, msg) -> None:
        """One input: serialized Image bytes or a CameraInfo."""
        try:
            if isinstance(msg, bytes):
                image = parse_image(msg, topic)
                self.sync.add_image(cam, image.stamp_ns, image, time.monotonic())
                return
            check_camera_info(msg, topic)
        except MvposeError as exc:
            self.invalid[cam] += 1  # throttled per camera, so one noisy camera does not hide another
            self.get_logger().get_child(cam).warning(f"skipping message: {exc}", throttle_duration_sec=1.0)
            return
        self.sync.add_info(cam, stamp_ns(msg), msg, time.monotonic())

    def _sized(self, sync_set: SyncSet) -> SyncSet | None:
        """The set without cameras whose Image size disagrees with its CameraInfo (counted invalid); None if empty."""
        sized, left_out = without_size_mismatches(sync_set, self.cameras)
        for cam, why in left_out.items():
            self.invalid[cam] += 1
            self.get_logger().get_child(cam).warning(
                f"skipping camera of set: {self.resolve_topic_name(camera_topics(cam)['image'])}: {why}",
                throttle_duration_sec=1.0)
        self.size_drops += sized is None
        return sized

    def _publish_set(self, sync_set: SyncSet) -> None:
        sync_set = self._sized(sync_set)
        if sync_set is None:
            return
        stamp = ns_to_stamp(sync_set.stamp_ns)
        for cam, pair in zip(self.cameras, sync_set.items):
            if pair is not None:
                image, info = pair
                info.header.stamp = stamp
                if self.outputs[cam][0].get_subscription_count():  # a re-stamped copy only for a taker
                    self.outputs[cam][0].publish(restamp(image.raw, sync_set.stamp_ns))
                self.outputs[cam][1].publish(info)
        self.set_pub.publish(String(data=json.dumps(set_report(sync_set, self.cameras))))

    def publish_status(self) -> None:
        status = self.sync.stats() | {"cameras": list(self.cameras), "invalid": dict(self.invalid)}
        if self.size_drops:
            status["sets_dropped"] = status["sets_dropped"] | {"size_mismatch": self.size_drops}
        self.status_pub.publish(String(data=json.dumps(status)))


def main(args=None) -> int:
    """Run sync_node until Ctrl-C or shutdown; returns 2 on a parameter error."""
    return spin_main(SyncNode, args, name="sync_node")


if __name__ == "__main__":
    sys.exit(main())
