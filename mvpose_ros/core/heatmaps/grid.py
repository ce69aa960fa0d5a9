"""The heatmap grid of a camera and ground truth drawn on it.

A heatmap grid covers the whole image of its camera at a lower resolution; its camera is the image
camera resized (``heatmap_camera``), so the 3D stage projects world points straight into heatmap pixels.
``render_ground_truth`` draws a Gaussian at the projection of every ground-truth joint: it exercises the
3D stage alone (its error is the 3D method's, not a detector's).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.core.heatmaps.maps import render_gaussians
from mvpose_ros.errors import MvposeError

__all__ = ["heatmap_camera", "render_ground_truth", "per_view_joints"]


def heatmap_camera(camera: Camera, width: int, height: int) -> Camera:
    """The camera of a ``width`` x ``height`` heatmap grid covering the whole image of ``camera``."""
    if width < 2 or height < 2:
        raise MvposeError(f"heatmap grid must be at least 2x2 pixels, got {width}x{height}")
    grid = camera.scaled(width / camera.width, height / camera.height)
    if (grid.width, grid.height) != (width, height):  # rounding in Camera.scaled: pin the grid size
        grid = replace(grid, width=width, height=height)
    return grid


def render_ground_truth(joints: np.ndarray, cameras: Sequence[Camera], sigma: float) -> np.ndarray:
    """Gaussian heatmaps at the projections of ``joints`` (J, 3) world metres in each heatmap camera.

    ``joints`` may also be (V, J, 3): each view its own (a camera captured off the others' clock sees the
    person at its own time). sigma in heatmap pixels. A joint that is NaN or behind a camera gives an
    all-zero map there. Returns (V, J, h, w) float32 (all cameras share one grid size). Raises MvposeError
    otherwise.
    """
    per_view = per_view_joints(joints, len(cameras))
    sizes = {(c.width, c.height) for c in cameras}
    if len(sizes) != 1:
        raise MvposeError(f"heatmap cameras must share one grid size, got {sorted(sizes)}")
    width, height = sizes.pop()
    uv = np.stack([camera.project(j) for camera, j in zip(cameras, per_view)])  # (V, J, 2), NaN behind a camera
    return render_gaussians(uv, width, height, sigma)


def per_view_joints(joints: np.ndarray, views: int, num_joints: int | None = None) -> np.ndarray:
    """(J, 3) joints shared by all views, or (V, J, 3) one set per view -> (V, J, 3); MvposeError otherwise."""
    joints = np.asarray(joints, dtype=np.float64)
    ok = joints.ndim == 2 or (joints.ndim == 3 and joints.shape[0] == views)
    if not ok or joints.shape[-1] != 3 or (num_joints is not None and joints.shape[-2] != num_joints):
        want = "J" if num_joints is None else num_joints
        raise MvposeError(f"ground truth joints must be ({want}, 3) or ({views}, {want}, 3), got {joints.shape}")
    return np.broadcast_to(joints, (views,) + joints.shape[-2:])
