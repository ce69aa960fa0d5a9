"""Heatmap messages of the graph: (J, h, w) float32 <-> sensor_msgs/Image '32FC<J>' (h x w x J interleaved).

``<cam>/heatmaps`` carries the maps, ``<cam>/heatmaps/camera_info`` the camera of the heatmap's own
pixel grid (same stamp), ``heatmaps/sets`` (std_msgs/String JSON ``{"stamp_ns", "cameras"}``) which
cameras a set holds, so the 3D stage knows when a set is whole.
"""

from __future__ import annotations

import json

import numpy as np
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.convert import array_to_image, image_to_array
from mvpose_ros.ros.sync import ns_to_stamp

__all__ = ["heatmap_topics", "heatmaps_to_image", "image_to_heatmaps", "HeatmapPublishers", "SETS_TOPIC"]

SETS_TOPIC = "heatmaps/sets"


def heatmap_topics(camera: str) -> dict[str, str]:
    """Relative topic names of one camera's heatmap outputs: ``maps``, ``info``, ``preview``."""
    return {"maps": f"{camera}/heatmaps", "info": f"{camera}/heatmaps/camera_info",
            "preview": f"{camera}/heatmaps/preview"}


def heatmaps_to_image(maps: np.ndarray, frame_id: str, stamp):
    """(J, h, w) -> Image '32FC<J>'."""
    maps = np.asarray(maps, dtype=np.float32)
    return array_to_image(np.moveaxis(maps, 0, -1), f"32FC{maps.shape[0]}", frame_id, stamp)


def image_to_heatmaps(msg, topic: str, num_joints: int, size: tuple[int, int] | None = None) -> np.ndarray:
    """Image '32FC<J>' -> (J, h, w) float32; ``size`` = (width, height) the camera_info says.

    The result is a read-only strided view of the message's buffer, not a copy: the caller that
    stacks the views of a set (rpsm_node) copies each map once. Raises MvposeError naming ``topic``
    for another encoding, joint count or size, or NaN/Inf values.
    """
    if msg.encoding != f"32FC{num_joints}":
        raise MvposeError(f"{topic}: heatmap encoding '{msg.encoding}' is not 32FC{num_joints}")
    if size is not None and (msg.width, msg.height) != tuple(size):
        raise MvposeError(f"{topic}: heatmap is {msg.width}x{msg.height} but its camera_info says "
                          f"{size[0]}x{size[1]}")
    maps = np.moveaxis(image_to_array(msg, topic), -1, 0)
    if not np.isfinite(maps).all():
        raise MvposeError(f"{topic}: heatmap holds NaN or Inf values")
    maps.flags.writeable = False
    return maps


class HeatmapPublishers:
    """A 2D stage's outputs: per camera the maps, their grid's camera_info and the preview, then the set report.

    The rgb8 preview is rendered only while somebody subscribes to it (as image_transport publishers do).
    """

    def __init__(self, node, cameras, qos) -> None:
        from mvpose_ros.stages.heatmap_sources import preview_rgb  # torch and cv2: the 2D stage's node only

        self._preview_rgb = preview_rgb
        kinds = {"maps": Image, "info": CameraInfo, "preview": Image}
        self.per_camera = {cam: {part: node.create_publisher(kinds[part], topic, qos)
                                 for part, topic in heatmap_topics(cam).items()} for cam in cameras}
        self.sets = node.create_publisher(String, SETS_TOPIC, qos)

    def publish(self, stamp_ns: int, cameras: list[str], grids: list, infos: list, maps, preview: bool) -> None:
        """One set: ``maps`` (V, J, h, w) on the ``grids`` cameras, whose CameraInfos ``infos`` are restamped."""
        stamp = ns_to_stamp(stamp_ns)
        for cam, grid, info, view in zip(cameras, grids, infos, maps):
            pubs = self.per_camera[cam]
            pubs["maps"].publish(heatmaps_to_image(view, grid.frame_id, stamp))
            info.header.stamp = stamp
            pubs["info"].publish(info)
            if preview and pubs["preview"].get_subscription_count():
                pubs["preview"].publish(array_to_image(self._preview_rgb(view), "rgb8", grid.frame_id, stamp))
        self.sets.publish(String(data=json.dumps({"stamp_ns": stamp_ns, "cameras": list(cameras)})))
