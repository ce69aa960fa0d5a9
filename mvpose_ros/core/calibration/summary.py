"""What a rig holds, as plain data: per camera its size, intrinsics, distortion, centre and viewing direction.

``mvpose calib show`` prints it (table or JSON); any tool that reports on a rig can use the same facts.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mvpose_ros.core.geometry.camera import Camera, CameraRig

__all__ = ["camera_summary", "rig_summary"]


def camera_summary(camera: Camera) -> dict[str, Any]:
    """Plain-data facts about one camera: size, intrinsics, distortion, centre and viewing direction (world)."""
    fx, fy = camera.K[0, 0], camera.K[1, 1]
    axis = camera.R[2]  # optical axis (camera z) in world coordinates
    return {
        "name": camera.name,
        "frame_id": camera.frame_id,
        "width": camera.width,
        "height": camera.height,
        "fx": float(fx),
        "fy": float(fy),
        "cx": float(camera.K[0, 2]),
        "cy": float(camera.K[1, 2]),
        "fov_deg": [math.degrees(2 * math.atan(camera.width / (2 * fx))),
                    math.degrees(2 * math.atan(camera.height / (2 * fy)))],
        "distortion_model": camera.dist_model,
        "D": camera.dist.tolist(),
        "centre_world_m": camera.center.tolist(),
        "optical_axis_world": axis.tolist(),
        "distance_to_origin_m": float(np.linalg.norm(camera.center)),
    }


def rig_summary(rig: CameraRig, source: str) -> dict[str, Any]:
    """{source, world_frame, cameras: [camera_summary, ...]}."""
    return {"source": source, "world_frame": rig.world_frame, "cameras": [camera_summary(c) for c in rig]}
