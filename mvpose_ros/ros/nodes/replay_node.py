"""replay_node: play an mvpose bag into the graph with its original header stamps.

Publishes every bag topic (or ``topics``, renamed by ``remap``) with the QoS it was recorded with
(transient local for latched topics such as /rig/calibration), publishes ``/clock`` (bag time), at
``rate`` times real time from ``start_offset`` s into the bag, optionally looping. The stored CDR bytes
are published as they are (``bag_play``). With ``max_in_flight`` > 0 at most that many frames (messages
on ``frame_topic``) are out without a ``/human_pose_3d`` of their stamp or later, so a graph runs as
fast as it keeps up without dropping sets (a frame with no pose after ``in_flight_timeout`` s counts
as lost). ``replay/status`` (latched JSON): messages, frames, lost, finished.
"""

from __future__ import annotations

import json
import sys
import threading

from geometry_msgs.msg import PoseArray
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from mvpose_ros.ros.bag_play import (
    BagMessages,
    InFlightWindow,
    bag_publishers,
    camera_image_topic,
    paced,
    parse_remaps,
    parse_waits,
    split_list,
    wait_for_subscribers,
)
from mvpose_ros.ros.graph_params import REPLAY_PARAMS
from mvpose_ros.ros.node_shell import GraphNode, spin_main
from mvpose_ros.ros.qos import output_qos, status_qos
from mvpose_ros.ros.sync import ns_to_stamp, stamp_ns

__all__ = ["ReplayNode", "main"]


class ReplayNode(GraphNode):
    """Publishes the bag from a thread; ``window`` holds the frames out and when each was played."""

    def __init__(self, **kwargs) -> None:
        super().__init__("replay_node", REPLAY_PARAMS, **kwargs)
        p = self.p
        remaps = parse_remaps(split_list(p["remap"]))
        self.bag = BagMessages(p["bag"], split_list(p["topics"]))
        self.pubs, self.skipped = bag_publishers(self, self.bag.topics, remaps)
        for topic, why in self.skipped.items():
            self.get_logger().warning(f"not playing {topic}: {why}")
        self.clock_pub = self.create_publisher(Clock, "/clock", output_qos(10)) if p["publish_clock"] else None
        self.status_pub = self.create_publisher(String, "replay/status", status_qos())
        self.create_subscription(PoseArray, "/human_pose_3d", self._on_pose, output_qos(50))
        self.window = InFlightWindow(p["max_in_flight"], p["in_flight_timeout"])
        self.counts = {"messages": 0, "frames": 0, "loops": 0}
        self.finished, self._stop = False, threading.Event()
        self.create_timer(1.0, self.publish_status)
        self._thread = threading.Thread(target=self._play, name="replay", daemon=True)
        self._thread.start()

    def _on_pose(self, msg: PoseArray) -> None:
        self.window.answered(stamp_ns(msg))

    def _play(self) -> None:
        p = self.p
        frame_topic = p["frame_topic"] or camera_image_topic(self.bag.topics)
        wanted = {frame_topic: 1} | parse_waits(split_list(p["wait_subscribers"]))
        wait_for_subscribers(self.pubs, wanted, self._stop)
        self._stop.wait(p["start_delay"])
        while not self._stop.is_set():
            offset = round(p["start_offset"] * 1e9)
            origin = self.bag.start_ns + offset
            for topic, stamp, raw in paced(self.bag.messages(offset), origin, p["rate"], self._stop):
                if topic == frame_topic:
                    self.window.wait_for_room(self._stop)
                    self.window.record(stamp)
                    self.counts["frames"] += 1
                if self.clock_pub is not None and stamp >= origin:
                    self.clock_pub.publish(Clock(clock=ns_to_stamp(stamp)))
                if topic in self.pubs:
                    self.pubs[topic].publish(raw)
                    self.counts["messages"] += 1
            if self._stop.is_set():
                return
            if not p["loop"]:
                break
            self.counts["loops"] += 1
        self.finished = True
        self.publish_status()

    def publish_status(self) -> None:
        """Publish the latched JSON counters."""
        status = self.counts | {"lost": self.window.lost, "finished": self.finished, "in_flight": len(self.window),
                                 "bag": str(self.bag.path), "skipped_topics": sorted(self.skipped)}
        self.status_pub.publish(String(data=json.dumps(status)))
        self.diagnostics.update(status)

    def destroy_node(self) -> None:
        if hasattr(self, "_thread"):
            self._stop.set()
            self._thread.join(timeout=2.0)
            self.bag.close()
        super().destroy_node()


def main(args=None) -> int:
    """Run replay_node until Ctrl-C or shutdown (it stays up after the bag: status stays); 2 on bad params."""
    return spin_main(ReplayNode, args, "replay_node")


if __name__ == "__main__":
    sys.exit(main())
