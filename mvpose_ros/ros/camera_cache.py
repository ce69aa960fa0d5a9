"""Cameras of the graph's nodes, rebuilt from CameraInfo only when a camera's info or rig pose changes.

Every set carries a CameraInfo per view, nearly always the same one. Building and checking a
``Camera`` from it runs a dozen numpy checks, and a new ``CameraRig`` re-stacks its parameters on
first use: work repeated for identical inputs on every set of every camera.
One entry per camera namespace, so the memory stays bounded when the info changes every frame.
"""

from __future__ import annotations

from collections.abc import Callable

from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.ros.convert import camera_info_to_camera

__all__ = ["CameraCache", "info_key"]


def info_key(msg) -> tuple:
    """The CameraInfo fields a Camera depends on, hashable (the stamp excluded)."""
    return (msg.header.frame_id, msg.width, msg.height, msg.distortion_model, tuple(msg.d), tuple(msg.k),
            tuple(msg.r), tuple(msg.p), msg.binning_x, msg.binning_y, msg.roi.x_offset, msg.roi.y_offset,
            msg.roi.width, msg.roi.height)


class CameraCache:
    """Per camera namespace: the last (info, pose) seen and the Camera (and derived value) built from it."""

    def __init__(self, derive: Callable[[Camera], object] | None = None) -> None:
        self.derive = derive
        self._entries: dict[str, tuple[tuple, Camera, Camera, object]] = {}
        self._rig: tuple[tuple[Camera, ...], CameraRig] | None = None

    def camera(self, cam: str, info, pose: Camera, topic: str) -> tuple[Camera, object]:
        """(camera from ``info`` + ``pose``, ``derive(camera)`` or None); raises MvposeError naming ``topic``."""
        key = info_key(info)
        hit = self._entries.get(cam)
        if hit is not None and hit[0] == key and hit[1] is pose:
            return hit[2], hit[3]
        camera = camera_info_to_camera(info, pose, topic)
        derived = self.derive(camera) if self.derive is not None else None
        self._entries[cam] = (key, pose, camera, derived)
        return camera, derived

    def rig(self, cameras: list[Camera]) -> CameraRig:
        """A CameraRig of ``cameras``, the same object while the cameras are the same objects."""
        cams = tuple(cameras)
        if self._rig is None or len(self._rig[0]) != len(cams) or any(a is not b for a, b in zip(self._rig[0], cams)):
            self._rig = (cams, CameraRig(cams))
        return self._rig[1]
