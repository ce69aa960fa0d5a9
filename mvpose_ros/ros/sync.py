"""Message-level helpers of the sync node: stamps, checks, topic names, set reports, parameters, outputs.

The matching itself is the pure ``mvpose_ros.core.timing.sync_policy`` (re-exported here); this module only
turns messages into what it needs and its results into what the graph publishes.
"""

from __future__ import annotations

import json
import re
import time
from functools import lru_cache

import numpy as np
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import String

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.core.timing.sync_policy import CameraSynchronizer, SyncSet
from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.image_cdr import restamp
from mvpose_ros.ros.params import ParamSpec
from mvpose_ros.ros.qos import QOS_CHOICES

__all__ = ["CameraSynchronizer", "SyncSet", "SYNC_PARAMS", "IMAGE_TRANSPORTS", "stamp_ns", "ns_to_stamp",
           "camera_topics", "check_camera_info", "set_report", "without_size_mismatches", "sync_status",
           "SyncPublishers"]

#: Values of sync_node's ``image_transport`` parameter (image_transport's names, plus auto).
IMAGE_TRANSPORTS = ("auto", "raw", "compressed")
#: Parameters of sync_node (see config/graph.yaml).
SYNC_PARAMS = (
    ParamSpec("cameras", "str_list", ["cam_0", "cam_1", "cam_2", "cam_3"],
              "camera namespaces; inputs <cam>/image_raw + <cam>/camera_info", min_items=1),
    ParamSpec("slop", "float", 0.010, "largest spread of capture stamps within one set (s)", 0.0, 1.0,
              read_only=False),
    ParamSpec("slop_periods", "float", 0.0, "slop follows the measured frame period: max(slop, this x period); "
              "0 = fixed slop, 0.5 = cameras up to half a period apart", 0.0, 0.5),
    ParamSpec("queue_size", "int", 10, "messages kept per input while waiting for partners", 1, 1000),
    ParamSpec("min_cameras", "int", 0, "fewest cameras a set may have once others go silent (0 = all)", 0, 1024),
    ParamSpec("camera_timeout", "float", 1.0, "a camera without messages this long is 'degraded' (s)",
              0.001, 3600.0),
    ParamSpec("jump_back", "float", 1.0, "a stamp this far back (s) means a restarted bag: queues reset",
              0.001, 1e9),
    ParamSpec("status_period", "float", 1.0, "period of the JSON status on sync/status (s)", 0.01, 3600.0),
    ParamSpec("input_qos", "str", "sensor_data", "QoS of the camera subscriptions", choices=QOS_CHOICES),
    ParamSpec("image_transport", "str", "auto", "camera images: raw <cam>/image_raw, compressed "
              "<cam>/image_raw/compressed, or auto (both subscribed; the first to deliver is the camera's)",
              choices=IMAGE_TRANSPORTS),
)

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


def stamp_ns(msg) -> int:
    """A message's ``header.stamp`` as integer nanoseconds."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def ns_to_stamp(ns: int):
    """Integer nanoseconds -> builtin_interfaces/Time."""
    from builtin_interfaces.msg import Time

    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def camera_topics(camera: str) -> dict[str, str]:
    """Relative topic names of one camera: inputs ``image``/``compressed``/``info``, outputs ``sync_image``/
    ``sync_compressed``/``sync_info`` (``compressed``: image_transport's CompressedImage beside the raw Image).

    Raises MvposeError when ``camera`` is not a valid ROS namespace (parameter 'cameras').
    """
    if not _NAME.match(camera):
        raise MvposeError(f"parameter 'cameras': '{camera}' is not a valid ROS namespace")
    return {"image": f"{camera}/image_raw", "compressed": f"{camera}/image_raw/compressed",
            "info": f"{camera}/camera_info", "sync_image": f"{camera}/sync/image_raw",
            "sync_compressed": f"{camera}/sync/image_raw/compressed", "sync_info": f"{camera}/sync/camera_info"}


def check_camera_info(msg, topic: str) -> None:
    """Raise MvposeError naming ``topic`` when a CameraInfo has bad size, K or distortion fields."""
    _check_info_fields(topic, msg.width, msg.height, msg.distortion_model, tuple(msg.d), tuple(msg.k))


@lru_cache(maxsize=256)
def _check_info_fields(topic: str, width: int, height: int, model: str, d: tuple, k: tuple) -> None:
    """The check itself, remembered for infos already found good (a failure raises, so is never cached)."""
    if width == 0 or height == 0:
        raise MvposeError(f"{topic}: CameraInfo has zero image size ({width}x{height})")
    info = {"width": width, "height": height, "distortion_model": model, "d": list(d), "k": list(k)}
    Camera.from_camera_info(info, np.eye(3), np.zeros(3), source=topic)


def without_size_mismatches(sync_set: SyncSet, cameras: tuple[str, ...]) -> tuple[SyncSet | None, dict[str, str]]:
    """The set without the cameras whose Image size disagrees with its CameraInfo, and why each was left out.

    Items are (image, camera_info) pairs with ``width`` and ``height``; the set stamp is recomputed from the
    cameras kept. None when no camera is kept.
    """
    items, stamps, left_out = list(sync_set.items), list(sync_set.stamps_ns), {}
    for k, (cam, pair) in enumerate(zip(cameras, sync_set.items)):
        if pair is not None and (pair[0].width, pair[0].height) != (pair[1].width, pair[1].height):
            left_out[cam] = (f"image is {pair[0].width}x{pair[0].height} but its camera_info says "
                             f"{pair[1].width}x{pair[1].height}")
            items[k] = stamps[k] = None
    if all(s is None for s in stamps):
        return None, left_out
    return SyncSet(min(s for s in stamps if s is not None), tuple(stamps), tuple(items)), left_out


def set_report(sync_set: SyncSet, cameras: tuple[str, ...]) -> dict:
    """JSON-ready description of a set: shared stamp, original capture stamps per camera, skew, missing."""
    return {
        "stamp_ns": sync_set.stamp_ns,
        "cameras": [c for c, s in zip(cameras, sync_set.stamps_ns) if s is not None],
        "missing": [c for c, s in zip(cameras, sync_set.stamps_ns) if s is None],
        "capture_stamps_ns": {c: s for c, s in zip(cameras, sync_set.stamps_ns) if s is not None},
        "skew_s": sync_set.skew_ns * 1e-9,
    }


def sync_status(stats: dict, cameras: tuple[str, ...], invalid: dict[str, int], size_drops: int) -> dict:
    """sync/status JSON: the synchronizer's counters, the cameras, invalid messages per camera, size drops."""
    status = stats | {"cameras": list(cameras), "invalid": dict(invalid)}
    if size_drops:
        status["sets_dropped"] = status["sets_dropped"] | {"size_mismatch": size_drops}
    return status


class SyncPublishers:
    """sync_node's outputs: per camera the re-stamped Image bytes and CameraInfo, then the set report.

    An Image is re-stamped and published only while somebody subscribes to it (as image_transport does);
    a CompressedImage goes out on ``<cam>/sync/image_raw/compressed``, re-stamped the same way.
    """

    def __init__(self, node, cameras: tuple[str, ...], qos) -> None:
        self.cameras = cameras
        self.per_camera = {cam: (node.create_publisher(Image, camera_topics(cam)["sync_image"], qos),
                                 node.create_publisher(CameraInfo, camera_topics(cam)["sync_info"], qos))
                           for cam in cameras}
        self.compressed = {cam: node.create_publisher(CompressedImage, camera_topics(cam)["sync_compressed"], qos)
                           for cam in cameras}
        self.sets = node.create_publisher(String, "sync/sets", qos)

    def publish(self, sync_set: SyncSet) -> None:
        """One set of (parsed Image, CameraInfo) pairs under its shared stamp, then its ``set_report``."""
        stamp = ns_to_stamp(sync_set.stamp_ns)
        for cam, pair in zip(self.cameras, sync_set.items):
            if pair is not None:
                image, info = pair
                info.header.stamp = stamp
                images, infos = self.per_camera[cam]
                images = self.compressed[cam] if getattr(image, "compressed", False) else images
                if images.get_subscription_count():
                    images.publish(restamp(image.raw, sync_set.stamp_ns))
                infos.publish(info)
        report = set_report(sync_set, self.cameras) | {"published_ns": time.time_ns()}  # wall clock: queue delays
        self.sets.publish(String(data=json.dumps(report)))
