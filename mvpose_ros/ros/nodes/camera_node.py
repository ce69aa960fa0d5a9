"""camera_node: one live camera into the graph. OpenCV capture -> JPEG CompressedImage + CameraInfo.

Reads ``source`` (a V4L2 device, an RTSP/HTTP stream, or a video file played at its own rate:
``io.camera_stream``) on a thread and publishes every frame on ``<camera>/image_raw/compressed``
(JPEG, ``jpeg_quality``) and ``<camera>/camera_info`` (the rig camera ``rig_camera`` of ``rig_file``),
stamped with the capture stamp and the rig camera's optical frame_id (``ros.camera_source``): the
topics sync_node reads. A stream that drops (or a file that ends) is reopened after a back-off
doubling from ``reconnect_min`` to ``reconnect_max`` s (``at_end: stop`` ends the node's capture
instead); no frame for ``stall_timeout`` s is logged as a stall (a stream's read is given up after
twice that, and the stream reopened). Frames of another size than the
rig's: with ``resolution_policy: scale`` the camera_info is scaled when the aspect ratio matches
(logged once), otherwise the frames are refused (an error logged once per size, counted in
``refused``) until the size is back. ``<camera>/camera_status`` (latched JSON): state, frames,
published, refused, opens, reconnects, stalls, size; the same on ``/diagnostics``.
"""

from __future__ import annotations

import json
import sys

from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage
from std_msgs.msg import String

from mvpose_ros.errors import MvposeError
from mvpose_ros.io.camera_stream import Backoff, CameraStream, CaptureLoop, Frame
from mvpose_ros.ros.camera_source import CAMERA_PARAMS, FrameFitter, frame_messages, rig_camera, topics
from mvpose_ros.ros.diagnostics import NodeDiagnostics
from mvpose_ros.ros.node_shell import spin_main
from mvpose_ros.ros.params import declare_parameters
from mvpose_ros.ros.qos import output_qos, status_qos
from mvpose_ros.ros.rig_source import load_rig_spec
from mvpose_ros.ros.sync import camera_topics

__all__ = ["CameraNode", "main"]


class CameraNode(Node):
    """Thin rclpy shell around ``CaptureLoop``; see the module docstring."""

    def __init__(self, name: str = "camera_node", **kwargs) -> None:
        super().__init__(name, **kwargs)
        p = self.p = declare_parameters(self, CAMERA_PARAMS)
        if not p["source"] or not p["rig_file"]:
            raise MvposeError(f"{name}: parameters 'source' and 'rig_file' are required")
        camera_topics(p["camera"])  # a valid namespace
        self.fitter = FrameFitter(rig_camera(load_rig_spec(p["rig_file"]), p["rig_camera"], p["camera"]),
                                  p["resolution_policy"])
        names = topics(p["camera"])
        self.image_pub = self.create_publisher(CompressedImage, names["compressed"], output_qos(5))
        self.info_pub = self.create_publisher(CameraInfo, names["info"], output_qos(5))
        self.status_pub = self.create_publisher(String, names["status"], status_qos())
        self.diagnostics = NodeDiagnostics(self, hardware_id=p["source"])
        self.counts = {"published": 0, "refused": 0}
        self.last_stamp_ns: int | None = None
        # a stalled stream is reported after stall_timeout, its read given up (and the stream reopened) at twice that
        stream = CameraStream(p["source"], p["real_rate"], timeout=2 * p["stall_timeout"], start_ns=p["start_ns"])
        self.loop = CaptureLoop(stream, self._on_frame, self._on_event, Backoff(p["reconnect_min"],
                                p["reconnect_max"]), p["stall_timeout"], p["at_end"])
        self.create_timer(min(0.5, p["stall_timeout"] / 2), lambda: self.loop.check_stall())
        self.create_timer(p["status_period"], self.publish_status)
        self.loop.start()

    def _on_event(self, kind: str, text: str) -> None:
        if kind in ("opened", "resumed", "stopped"):  # one call site per severity (rclpy's rule)
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)

    def _on_frame(self, frame: Frame) -> None:
        """Capture thread: one frame, published unless its size is refused."""
        if self.fitter.fit(frame.size) and self.fitter.why:
            if self.fitter.fitted is not None:
                self.get_logger().warning(f"{self.p['camera']}: {self.fitter.why}")
            else:
                self.get_logger().error(f"{self.p['camera']}: {self.fitter.why}; frames refused")
        if self.fitter.info is None:
            self.counts["refused"] += 1
            return
        image, info = frame_messages(frame, self.fitter.info, self.p["jpeg_quality"])
        self.image_pub.publish(image)
        self.info_pub.publish(info)
        self.counts["published"] += 1
        self.last_stamp_ns = frame.stamp_ns

    @property
    def finished(self) -> bool:
        """The capture stopped (``at_end: stop`` after the end of a file)."""
        return self.loop.finished

    def status(self) -> dict:
        size = self.fitter.size
        return {"camera": self.p["camera"], "source": self.p["source"], "state": self.loop.state,
                "frames": self.loop.counts["frames"], "published": self.counts["published"],
                "dropped": {"refused_size": self.counts["refused"]},
                "opens": self.loop.counts["opens"], "reconnects": self.loop.counts["reconnects"],
                "stalls": self.loop.counts["stalls"], "open_failures": self.loop.counts["open_failures"],
                "size": None if size is None else list(size), "camera_info": self.fitter.why or "as calibrated",
                "last_stamp_ns": self.last_stamp_ns}

    def publish_status(self) -> None:
        status = self.status()
        self.status_pub.publish(String(data=json.dumps(status)))
        self.diagnostics.update(status)

    def destroy_node(self) -> None:
        loop = getattr(self, "loop", None)
        if loop is not None:
            loop.stop()
        super().destroy_node()


def main(args=None) -> int:
    """Run camera_node until Ctrl-C or shutdown; returns 2 on a parameter error."""
    return spin_main(CameraNode, args, "camera_node")


if __name__ == "__main__":
    sys.exit(main())
