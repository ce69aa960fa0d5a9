"""Playing a rosbag2 bag into ROS: message classes, recorded QoS, remapping, raw messages in bag order.

Bags hold CDR-serialized messages, which is what rclpy's ``Publisher.publish(bytes)`` sends as is:
replay publishes the stored bytes unchanged (exact, original header stamps, no decode/encode).
"""

from __future__ import annotations

import importlib
import threading
import time
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mvpose_ros.errors import MvposeError

__all__ = ["message_class", "recorded_qos", "split_list", "parse_remaps", "parse_waits", "BagMessages",
           "InFlightWindow", "bag_publishers", "wait_for_subscribers", "paced", "camera_image_topic"]


def message_class(msgtype: str) -> type:
    """The rclpy message class of 'pkg/msg/Name'. Raises MvposeError when it is not installed."""
    try:
        package, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as exc:
        raise MvposeError(f"message type '{msgtype}' is not available to rclpy ({exc})") from exc


def recorded_qos(profiles: Sequence) -> QoSProfile:
    """An rclpy QoS from a bag connection's offered QoS profiles: transient_local when any offered it."""
    latched = any(getattr(q.durability, "name", "") == "TRANSIENT_LOCAL" for q in profiles)
    best_effort = bool(profiles) and all(getattr(q.reliability, "name", "") == "BEST_EFFORT" for q in profiles)
    depth = max([int(q.depth) for q in profiles if int(q.depth) > 0] or [10])
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1 if latched else depth,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
                      reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE)


def camera_image_topic(topics, camera: str = "cam_0") -> str:
    """The image topic of ``camera`` among a bag's ``topics``: ``/<cam>/image_raw`` where there is one, else its
    ``/compressed`` (image_transport's JPEG/PNG transport); the raw name when the bag has neither.
    """
    raw = f"/{camera}/image_raw"
    return raw if raw in topics or f"{raw}/compressed" not in topics else f"{raw}/compressed"


def split_list(text: str) -> list[str]:
    """'a, b,c' -> ['a', 'b', 'c'] (empty items dropped)."""
    return [item.strip() for item in text.split(",") if item.strip()]


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    """['FROM:=TO', ...] -> {FROM: TO}. Raises MvposeError naming parameter 'remap'."""
    remaps = {}
    for item in items:
        source, sep, target = item.partition(":=")
        if not sep or not source or not target:
            raise MvposeError(f"parameter 'remap': '{item}' is not of the form FROM:=TO")
        remaps[source] = target
    return remaps


def parse_waits(items: Sequence[str]) -> dict[str, int]:
    """['TOPIC=N' or 'TOPIC', ...] -> {TOPIC: N (default 1)}. Raises MvposeError naming 'wait_subscribers'."""
    waits = {}
    for item in items:
        topic, sep, count = item.partition("=")
        if not topic or (sep and not count.isdigit()):
            raise MvposeError(f"parameter 'wait_subscribers': '{item}' is not of the form TOPIC=N")
        waits[topic] = int(count) if sep else 1
    return waits


class BagMessages:
    """A bag's raw messages in time order: ``topics`` {bag topic: (msgtype, qos profiles)}, ``messages()``."""

    def __init__(self, path: str | Path, topics: Sequence[str] = ()) -> None:
        from rosbags.rosbag2 import Reader

        self.path = Path(path)
        if not self.path.exists():
            raise MvposeError(f"parameter 'bag': '{self.path}' does not exist")
        try:
            self.reader = Reader(self.path)
            self.reader.open()
        except Exception as exc:  # rosbags raises several kinds for a bad bag
            raise MvposeError(f"bag '{self.path}' cannot be opened ({type(exc).__name__}: {exc})") from exc
        known = {c.topic for c in self.reader.connections}
        unknown = sorted(set(topics) - known)
        if unknown:
            raise MvposeError(f"parameter 'topics': bag '{self.path}' has no topic(s) {unknown}")
        self.connections = [c for c in self.reader.connections if not topics or c.topic in topics]
        self.topics = {c.topic: (c.msgtype, list(c.ext.offered_qos_profiles)) for c in self.connections}
        self.start_ns = self.reader.start_time

    def messages(self, start_offset_ns: int = 0) -> Iterator[tuple[str, int, bytes]]:
        """(topic, bag time ns, CDR bytes) from ``start_offset_ns`` after the bag's start, in time order.

        The last message before the offset of every latched (transient local) topic comes first.
        """
        start = self.start_ns + start_offset_ns
        latched = [c for c in self.connections if recorded_qos(c.ext.offered_qos_profiles).durability
                   == DurabilityPolicy.TRANSIENT_LOCAL]
        if start_offset_ns > 0 and latched:  # state topics (rig, tf_static) are played even when skipped
            last = {conn.topic: (conn.topic, stamp, bytes(raw))
                    for conn, stamp, raw in self.reader.messages(latched, stop=start)}
            yield from last.values()
        for conn, stamp, raw in self.reader.messages(self.connections, start=start):
            yield conn.topic, stamp, bytes(raw)

    def close(self) -> None:
        self.reader.close()


class InFlightWindow:
    """Frames played but not yet answered by a pose of their stamp or later, at most ``limit`` (0: no limit).

    The player thread calls ``wait_for_room`` then ``record``; the pose callback calls ``answered``. A frame
    unanswered for ``timeout`` s is given up on and counted in ``lost``, so one lost set cannot stall a bag.
    ``sent`` maps each frame stamp to its monotonic play time (the newest 100,000), for latencies.
    """

    def __init__(self, limit: int, timeout: float) -> None:
        self.limit, self.timeout, self.lost = int(limit), float(timeout), 0
        self.pending: deque[tuple[int, float]] = deque()
        self.sent: dict[int, float] = {}
        self._cv = threading.Condition()

    def __len__(self) -> int:
        return len(self.pending)

    def wait_for_room(self, stop: threading.Event) -> None:
        with self._cv:
            while self.limit and len(self.pending) >= self.limit and not stop.is_set():
                if time.monotonic() - self.pending[0][1] > self.timeout:
                    self.pending.popleft()
                    self.lost += 1
                    continue
                self._cv.wait(0.01)

    def record(self, stamp_ns: int) -> None:
        with self._cv:
            now = time.monotonic()
            if self.limit:
                self.pending.append((stamp_ns, now))
            self.sent[stamp_ns] = now
            if len(self.sent) > 100_000:
                self.sent.pop(next(iter(self.sent)))

    def answered(self, stamp_ns: int) -> None:
        with self._cv:
            while self.pending and self.pending[0][0] <= stamp_ns:
                self.pending.popleft()
            self._cv.notify_all()


def bag_publishers(node, topics: dict[str, tuple[str, list]], remaps: dict[str, str]) -> tuple[dict, dict[str, str]]:
    """A publisher per bag topic (named as ``remaps`` says, with its recorded QoS), and the topics left out, why.

    A topic whose message type rclpy lacks (e.g. tf2_msgs not installed) is left out so the rest still plays.
    """
    pubs, skipped = {}, {}
    for topic, (msgtype, profiles) in topics.items():
        try:
            kind = message_class(msgtype)
        except MvposeError as exc:
            skipped[topic] = str(exc)
            continue
        pubs[topic] = node.create_publisher(kind, remaps.get(topic, topic), recorded_qos(profiles))
    return pubs, skipped


def wait_for_subscribers(pubs: dict, wanted: dict[str, int], stop: threading.Event, timeout: float = 30.0) -> None:
    """Wait until each ``wanted`` topic among ``pubs`` has its number of subscribers, ``timeout`` s, or ``stop``.

    A graph started with the player needs a moment to match; a topic not played is not waited for.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not stop.is_set() and any(
            topic in pubs and pubs[topic].get_subscription_count() < n for topic, n in wanted.items()):
        stop.wait(0.01)


def paced(messages: Iterable[tuple[str, int, bytes]], origin_ns: int, rate: float,
          stop: threading.Event) -> Iterator[tuple[str, int, bytes]]:
    """(topic, bag time ns, bytes) each when due: ``rate`` times bag time after ``origin_ns`` (0: at once).

    Time counts from the first message asked for; the messages end early once ``stop`` is set.
    """
    wall0 = time.monotonic()
    for topic, stamp, raw in messages:
        if stop.is_set():
            return
        if rate > 0:
            stop.wait(max(0.0, wall0 + (stamp - origin_ns) * 1e-9 / rate - time.monotonic()))
        yield topic, stamp, raw
