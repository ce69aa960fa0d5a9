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
image nobody subscribes to is not re-published (as image_transport publishers do). A camera may send
raw ``<cam>/image_raw`` or JPEG/PNG ``<cam>/image_raw/compressed`` (out on ``<cam>/sync/image_raw/compressed``,
never decoded here). ``image_transport`` ``auto`` subscribes both and takes, per camera, the first that
delivers (the other is then ignored); ``raw`` or ``compressed`` subscribes that one only, so a driver
that publishes through image_transport encodes only what is used.
"""

from __future__ import annotations

import json
import sys
import time
from functools import partial

from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import String

from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.diagnostics import NodeDiagnostics
from mvpose_ros.ros.image_cdr import parse_compressed, parse_image
from mvpose_ros.ros.node_shell import spin_main
from mvpose_ros.ros.params import declare_parameters, reject_invalid_updates
from mvpose_ros.ros.qos import input_qos, output_qos, status_qos
from mvpose_ros.ros.sync import (
    SYNC_PARAMS,
    CameraSynchronizer,
    SyncPublishers,
    SyncSet,
    camera_topics,
    check_camera_info,
    stamp_ns,
    sync_status,
    without_size_mismatches,
)

__all__ = ["SyncNode", "main"]


class SyncNode(Node):
    """Thin rclpy shell around CameraSynchronizer; see the module docstring for topics."""

    def __init__(self, **kwargs) -> None:
        super().__init__("sync_node", **kwargs)
        p = declare_parameters(self, SYNC_PARAMS)
        self.cameras = tuple(p["cameras"])
        self.topics = {cam: {part: self.resolve_topic_name(name) for part, name in camera_topics(cam).items()}
                       for cam in self.cameras}
        self.sync = CameraSynchronizer(self.cameras, p["slop"], p["queue_size"], p["min_cameras"] or None,
                                       p["camera_timeout"], p["jump_back"], p["slop_periods"])
        reject_invalid_updates(self, SYNC_PARAMS, self._on_params)
        self.invalid = {cam: 0 for cam in self.cameras}
        self.size_drops = 0  # sets left with no camera whose image and camera_info sizes agree
        qos_in = input_qos(p["input_qos"], p["queue_size"])
        for cam, names in self.topics.items():
            for kind, part in ((Image, "image"), (CompressedImage, "compressed"), (CameraInfo, "info")):
                if p["image_transport"] == {"image": "compressed", "compressed": "raw"}.get(part):
                    continue
                self.create_subscription(kind, names[part], partial(self._on_msg, cam, names[part]), qos_in,
                                         raw=kind is not CameraInfo)
        self.parsers = {names["image"]: parse_image for names in self.topics.values()}
        self.parsers |= {names["compressed"]: parse_compressed for names in self.topics.values()}
        self.transport: dict[str, str] = {}  # camera -> the image topic it delivers on (the first to deliver)
        self.set_pubs = SyncPublishers(self, self.cameras, output_qos(p["queue_size"]))
        self.status_pub = self.create_publisher(String, "sync/status", status_qos())
        self.diagnostics = NodeDiagnostics(self)  # /diagnostics beside sync/status (ros.diagnostics)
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
                if self.transport.setdefault(cam, topic) != topic:
                    return
                image = self.parsers[topic](msg, topic)
                self.sync.add_image(cam, image.stamp_ns, image, time.monotonic())
                return
            check_camera_info(msg, topic)
        except MvposeError as exc:
            return self._invalid(cam, f"skipping message: {exc}")
        self.sync.add_info(cam, stamp_ns(msg), msg, time.monotonic())

    def _invalid(self, cam: str, text: str) -> None:
        self.invalid[cam] += 1  # throttled per camera, so one noisy camera does not hide another
        self.get_logger().get_child(cam).warning(text, throttle_duration_sec=1.0)

    def _publish_set(self, sync_set: SyncSet) -> None:
        """A set without the cameras whose Image size disagrees with its CameraInfo (counted invalid)."""
        sized, left_out = without_size_mismatches(sync_set, self.cameras)
        for cam, why in left_out.items():
            self._invalid(cam, f"skipping camera of set: {self.transport.get(cam, self.topics[cam]['image'])}: {why}")
        self.size_drops += sized is None
        if sized is not None:
            self.set_pubs.publish(sized)

    def publish_status(self) -> None:
        status = sync_status(self.sync.stats(), self.cameras, self.invalid, self.size_drops)
        self.status_pub.publish(String(data=json.dumps(status)))
        self.diagnostics.update(status)


def main(args=None) -> int:
    """Run sync_node until Ctrl-C or shutdown; returns 2 on a parameter error."""
    return spin_main(SyncNode, args, name="sync_node")


if __name__ == "__main__":
    sys.exit(main())
