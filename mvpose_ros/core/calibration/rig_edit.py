"""Edits of a whole rig that calibration imports need: a new world frame, new image sizes."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from mvpose_ros.core.calibration._fields import checked_rotation, number_matrix
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError

__all__ = ["change_world", "with_image_sizes"]


def change_world(
    rig: CameraRig,
    R_new_from_old: np.ndarray,
    t_new_from_old: np.ndarray | None = None,
    world_frame: str | None = None,
) -> CameraRig:
    """The same cameras with poses in a new world where ``p_new = R_new_from_old @ p_old + t_new_from_old``.

    Pixels do not change: a point projects to the same pixel from either world.
    ``t_new_from_old`` is in metres (default zero); ``world_frame`` renames the frame.
    """
    A = checked_rotation(number_matrix(np.asarray(R_new_from_old).tolist(), (3, 3), "R_new_from_old"),
                         "R_new_from_old")
    b = np.zeros(3) if t_new_from_old is None else number_matrix(np.asarray(t_new_from_old).tolist(), (3,),
                                                                  "t_new_from_old")
    cameras = []
    for camera in rig:
        # x_cam = R p_old + t = R A^T (p_new - b) + t
        R = camera.R @ A.T
        cameras.append(replace(camera, R=R, t=camera.t - R @ b))
    return CameraRig(tuple(cameras), world_frame=world_frame or rig.world_frame)


def with_image_sizes(rig: CameraRig, sizes: Mapping[str, tuple[int, int]]) -> CameraRig:
    """The rig with some cameras' (width, height) replaced and K kept.

    That is right when the delivered image is the calibrated one cropped at its
    right or bottom edge (e.g. video encoded 1080 wide from a 1088-wide sensor
    window), not when it was resized. Raises MvposeError for unknown names.
    """
    unknown = sorted(set(sizes) - set(rig.names))
    if unknown:
        raise MvposeError(f"image size given for unknown camera(s) {', '.join(unknown)} (rig has {rig.names})")
    cameras = tuple(
        replace(camera, width=int(sizes[camera.name][0]), height=int(sizes[camera.name][1]))
        if camera.name in sizes else camera
        for camera in rig
    )
    return CameraRig(cameras, world_frame=rig.world_frame)
