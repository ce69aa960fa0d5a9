"""The views of an assembled set a stage can use: whole, placed by the rig, their Camera built (no rclpy).

A set (``stamp_sets.StampSet``) holds per camera the messages of one stamp. A stage (fusion_node,
rpsm_node) needs of each a world camera: the rig camera its CameraInfo's frame_id names, with the
info's intrinsics (``CameraCache``), and maybe a value converted from its other messages (heatmaps).
A camera that fails any of these is left out of its set with the reason, so the node counts and logs
it and the set goes on with the others.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.errors import MvposeError
from mvpose_ros.ros.camera_cache import CameraCache

__all__ = ["SetView", "set_views", "view_drop_reason"]


@dataclass(frozen=True)
class SetView:
    """One usable camera of a set: ``camera`` from its info + rig pose, ``derived`` by the cache, ``value``."""

    cam: str
    camera: Camera
    derived: object
    value: object
    parts: Mapping[str, object]


def set_views(entry, cameras: Sequence[str], parts: Sequence[str], rig, cache: CameraCache,
              info_topics: Mapping[str, str], convert: Callable[[str, Mapping], object] | None = None,
              ) -> tuple[list[SetView], dict[str, MvposeError]]:
    """The usable views of ``entry`` in the order of ``cameras``, and the cameras left out with why.

    A camera counts when it has every part in ``parts`` (one is its CameraInfo, ``info``), ``rig``
    (``pose_for(frame_id, cam)``) places it, ``convert(cam, its parts)`` (if given) succeeds, and its
    Camera builds; errors name ``info_topics[cam]`` (or the topic ``convert`` names).
    """
    whole, views, left_out = set(entry.whole(parts)), [], {}
    for cam in (c for c in cameras if c in whole):
        got, topic = entry.cameras[cam], info_topics[cam]
        info = got["info"]
        try:
            pose = rig.pose_for(info.header.frame_id, cam)
            if pose is None:
                raise MvposeError(f"{topic}: no rig camera has frame_id '{info.header.frame_id}'")
            value = convert(cam, got) if convert is not None else None
            camera, derived = cache.camera(cam, info, pose, topic)
        except MvposeError as exc:
            left_out[cam] = exc
            continue
        views.append(SetView(cam, camera, derived, value, got))
    return views, left_out


def view_drop_reason(shapes: Sequence[tuple], min_views: int) -> str | None:
    """Why a set of views with these heatmap shapes cannot be estimated (a drop counter's name), or None."""
    if len(shapes) < min_views:
        return "too_few_views"
    if len(set(shapes)) != 1:
        return "grid_sizes_differ"
    return None
