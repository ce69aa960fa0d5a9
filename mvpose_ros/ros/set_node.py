"""A graph node whose inputs come per camera and stamp and are assembled into sets (fusion_node, rpsm_node).

``SetNode`` subscribes each camera's parts (a CameraInfo is checked before it counts), the upstream
set reports (with each camera's capture stamp) and global parts (ground truth; a ``sampled`` one is
taken at each camera's capture time), gathers them by exact stamp (``StampAssembler``), and
hands every set that is ready, once the rig is known, to the node's ``on_set``. Flushing of
unfinished sets runs on a timer. ``views`` turns a set into its usable cameras (``set_views``),
counting and logging each camera left out.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from functools import partial

from std_msgs.msg import String

from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.camera_cache import CameraCache
from mvpose_ros.ros.node_shell import GraphNode
from mvpose_ros.ros.set_views import SetView, set_views
from mvpose_ros.ros.stamp_sets import StampAssembler, StampSet, read_set_report
from mvpose_ros.ros.sync import check_camera_info, stamp_ns

__all__ = ["SetNode"]


class SetNode(GraphNode):
    """GraphNode + ``assemble`` / ``subscribe_*`` / ``views``; ``topics[cam][part]`` = resolved topic names."""

    def __init__(self, name: str, specs, **kwargs) -> None:
        super().__init__(name, specs, **kwargs)
        self.topics: dict[str, dict[str, str]] = {cam: {} for cam in self.cameras}

    def on_set(self, entry: StampSet) -> None:
        """One ready set (its rig known): the node's work."""
        raise NotImplementedError

    def assemble(self, parts: Sequence[str], global_parts: Sequence[str], min_cameras: int,
                 sampled: Sequence[str] = ()) -> None:
        """Gather inputs into sets of ``parts`` per camera (+ ``global_parts``, + ``sampled`` at each camera's
        capture stamp), flushed after ``set_timeout``.
        """
        p = self.p
        self.sets = StampAssembler(self.cameras, parts, global_parts, p["set_timeout"], p["camera_timeout"],
                                   min_cameras, sampled=sampled)
        self.create_timer(min(0.05, p["set_timeout"] / 2), lambda: self._hand_out(self.sets.poll(time.monotonic())))

    def subscribe_part(self, kind: type, cam: str, part: str, name: str, qos) -> None:
        """Messages on ``name`` are part ``part`` of ``cam``'s sets (part ``info``: a checked CameraInfo)."""
        self.topics[cam][part] = self.resolve_topic_name(name)
        self.create_subscription(kind, name, partial(self._on_part, cam, part), qos)

    def subscribe_reports(self, name: str, qos) -> None:
        """Set reports (``{"stamp_ns", "cameras"}`` JSON) on ``name`` say which cameras each set holds."""
        self.create_subscription(String, name, partial(self._on_report, name, self.resolve_topic_name(name)), qos)

    def subscribe_global(self, kind: type, part: str, name: str, convert: Callable, qos) -> None:
        """``convert(msg)`` of the messages on ``name`` is the global part ``part`` of the set of their stamp."""
        self.create_subscription(kind, name, lambda msg: self._hand_out(
            self.sets.add(stamp_ns(msg), None, part, convert(msg), time.monotonic())), qos)

    def _on_part(self, cam: str, part: str, msg) -> None:
        if part == "info":
            try:
                check_camera_info(msg, self.topics[cam]["info"])
            except MvposeError as exc:
                return self.invalid_input(cam, exc)
        self._hand_out(self.sets.add(stamp_ns(msg), cam, part, msg, time.monotonic()))

    def _on_report(self, name: str, topic: str, msg: String) -> None:
        try:
            report = read_set_report(msg.data, topic)
        except MvposeError as exc:
            return self.invalid_input(name, exc)
        self._hand_out(self.sets.expect(report.stamp_ns, report.cameras, time.monotonic(), report.capture_ns))

    def _hand_out(self, entries: list[StampSet]) -> None:
        for entry in self.with_rig(entries):
            self.on_set(entry)

    def views(self, entry: StampSet, cache: CameraCache,
              convert: Callable[[str, Mapping], object] | None = None) -> list[SetView]:
        """The set's usable cameras in ``cameras`` order (``set_views``); each one left out is counted invalid."""
        views, left_out = set_views(entry, self.cameras, self.sets.parts, self.rig, cache,
                                    {cam: self.topics[cam]["info"] for cam in self.cameras}, convert)
        for cam, exc in left_out.items():
            self.invalid_input(cam, exc)
        return views
