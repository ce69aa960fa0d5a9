"""Record topics of a running graph into a rosbag2 bag (rosbags writer), as raw CDR bytes.

Subscriptions are ``raw=True``: the bytes DDS delivered go into the bag unchanged; the bag time of a
message is its receive time (ns, ``time.time_ns``), as ``ros2 bag record`` does. One writer, so the
node must run in a single-threaded executor (callbacks never overlap). A transient-local topic (the
latched ``/rig/calibration``, ``/tf_static``) is subscribed transient local, so it is recorded even when
published before the recorder joined, and is written with the latched offered QoS, so the recording
plays it latched again and reads as self-contained (``bag_schema``). A topic whose message type rclpy
lacks (tf2_msgs where it is not installed) is left out and listed in ``skipped``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosbags.rosbag2 import Writer

from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_schema import RIG_TOPIC, topic_qos, typestore
from mvpose_ros.ros.bag_play import message_class

__all__ = ["BagRecorder"]


class BagRecorder(Node):
    """Records ``topics`` [(topic, msgtype, qos)] into a new bag at ``path``; ``close()`` finishes it."""

    def __init__(self, path: str | Path, topics: Sequence[tuple[str, str, QoSProfile]], **kwargs) -> None:
        super().__init__("bag_recorder", **kwargs)
        self.path = Path(path)
        if self.path.exists():
            raise MvposeError(f"--record: '{self.path}' exists already; choose a new output path")
        self.writer = Writer(self.path, version=Writer.VERSION_LATEST)
        self.writer.open()
        self.counts: dict[str, int] = {}
        self.skipped: dict[str, str] = {}
        store = typestore()
        for topic, msgtype, qos in topics:
            try:
                kind = message_class(msgtype)
            except MvposeError as exc:
                self.skipped[topic] = str(exc)
                continue
            latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
            offered = topic_qos(RIG_TOPIC if latched else topic)  # the profile a static broadcaster offers
            conn = self.writer.add_connection(topic, msgtype, typestore=store, offered_qos_profiles=[offered])
            self.counts[topic] = 0
            self.create_subscription(kind, topic, lambda raw, c=conn: self._write(c, raw), qos, raw=True)

    def _write(self, conn, raw: bytes) -> None:
        if self.writer is not None:
            self.writer.write(conn, time.time_ns(), raw)
            self.counts[conn.topic] += 1

    def close(self) -> None:
        """Finish the bag (index, metadata.yaml)."""
        if self.writer is not None:
            writer, self.writer = self.writer, None
            writer.close()
