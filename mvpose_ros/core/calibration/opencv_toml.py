"""OpenCV-style calibration in TOML, as Pose2Sim and anipose write it.

One table per camera (other tables, such as ``[metadata]``, are skipped)::

    [cam_01]
    name = "cam_01"
    size = [1088.0, 1920.0]            # width, height
    matrix = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    distortions = [k1, k2, p1, p2]     # OpenCV order; k3 optional
    rotation = [rx, ry, rz]            # Rodrigues vector, world -> camera
    translation = [tx, ty, tz]         # metres, x_cam = R x_world + t
    fisheye = false

Fisheye calibrations are refused (different model). The h36m distortion model
cannot be written (OpenCV has no equivalent); load H36M with
``distortion='plumb_bob'`` first.
"""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from mvpose_ros.core.calibration._fields import camera_or_error, integer, number_matrix, read_text, text, write_text
from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.errors import MvposeError

__all__ = ["load_opencv_toml", "save_opencv_toml", "opencv_toml_text"]

_CAMERA_KEYS = ("size", "matrix", "distortions", "rotation", "translation")
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _camera(key: str, table: dict[str, Any], source: str) -> Camera:
    where = f"{source}: camera [{key}]"
    missing = [field for field in _CAMERA_KEYS if field not in table]
    if missing:
        raise MvposeError(f"{where}: missing field(s) {', '.join(missing)}")
    fisheye = table.get("fisheye", False)
    if not isinstance(fisheye, bool):
        raise MvposeError(f"{where}: field 'fisheye' must be true or false, got {fisheye!r}")
    if fisheye:
        raise MvposeError(f"{where}: fisheye calibrations are not supported (only the OpenCV pinhole model)")
    name = text(table.get("name", key), f"{where}: field 'name'", allow_int=True)
    size = table["size"]
    if not isinstance(size, list) or len(size) != 2:
        raise MvposeError(f"{where}: field 'size' must be [width, height], got {size!r}")
    width = integer(size[0], f"{where}: field 'size' width")
    height = integer(size[1], f"{where}: field 'size' height")
    dist = table["distortions"]
    if not isinstance(dist, list) or len(dist) not in (0, 4, 5, 8):
        raise MvposeError(f"{where}: field 'distortions' must list 4 or 5 OpenCV coefficients (k1 k2 p1 p2 [k3])")
    dist = number_matrix(dist, (len(dist),), f"{where}: field 'distortions'")
    if dist.size == 8 and np.any(dist[5:]):
        raise MvposeError(f"{where}: field 'distortions' uses the rational model (k4..k6 non-zero), not supported")
    rvec = number_matrix(table["rotation"], (3,), f"{where}: field 'rotation'")
    import cv2  # here, not with the module: every node loads the calibration readers, few read this format

    R, _ = cv2.Rodrigues(rvec.reshape(3, 1))
    return camera_or_error(
        where,
        K=number_matrix(table["matrix"], (3, 3), f"{where}: field 'matrix'"),
        R=R,
        t=number_matrix(table["translation"], (3,), f"{where}: field 'translation'"),
        width=width,
        height=height,
        dist=dist[:5] if dist.size else [],
        dist_model="plumb_bob" if dist.size else "none",
        name=name,
    )


def load_opencv_toml(path: str | Path) -> CameraRig:
    """Read an OpenCV/Pose2Sim TOML calibration; cameras in file order.

    Raises MvposeError naming the file, camera table and field.
    """
    source = str(path)
    try:
        data = tomllib.loads(read_text(path, "TOML calibration"))
    except tomllib.TOMLDecodeError as exc:
        raise MvposeError(f"{source}: not valid TOML ({exc})") from exc
    cameras = [
        _camera(key, table, source)
        for key, table in data.items()
        if isinstance(table, dict) and any(field in table for field in _CAMERA_KEYS + ("name",))
    ]
    if not cameras:
        raise MvposeError(f"{source}: no camera tables (a table with size, matrix, distortions, rotation, translation)")
    names = [camera.name for camera in cameras]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise MvposeError(f"{source}: duplicate camera name(s) {', '.join(duplicates)}")
    return CameraRig(tuple(cameras))


def _toml_list(values: Any) -> str:
    if isinstance(values, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_list(v) for v in values) + "]"
    return repr(float(values))


def _opencv_distortion(camera: Camera) -> list[float]:
    if camera.dist_model == "h36m":
        raise MvposeError(
            f"camera '{camera.name}' uses the h36m distortion model, which OpenCV TOML cannot hold; "
            "load Human3.6M with distortion='plumb_bob' (its OpenCV approximation) to export it"
        )
    if camera.dist_model == "none":
        return [0.0, 0.0, 0.0, 0.0]
    dist = camera.dist.tolist()
    return dist if dist[4] != 0 else dist[:4]


def opencv_toml_text(rig: CameraRig) -> str:
    """The rig in Pose2Sim's TOML layout.

    Numbers are written in round-trip repr; only R changes, through its
    Rodrigues vector, by ~1e-15. frame_id is not stored (TOML has no field).
    """
    import cv2

    parts = []
    for camera in rig:
        key = camera.name if _BARE_KEY.match(camera.name) else json.dumps(camera.name, ensure_ascii=False)
        rvec, _ = cv2.Rodrigues(camera.R)
        parts.append("\n".join([
            f"[{key}]",
            f"name = {json.dumps(camera.name, ensure_ascii=False)}",
            f"size = {_toml_list([camera.width, camera.height])}",
            f"matrix = {_toml_list(camera.K)}",
            f"distortions = {_toml_list(_opencv_distortion(camera))}",
            f"rotation = {_toml_list(rvec.ravel())}",
            f"translation = {_toml_list(camera.t)}",
            "fisheye = false",
        ]))
    parts.append("[metadata]\nadjusted = false\nerror = 0.0")
    return "\n\n".join(parts) + "\n"


def save_opencv_toml(rig: CameraRig, path: str | Path) -> Path:
    """Write ``rig`` as OpenCV/Pose2Sim TOML; returns the path. Raises MvposeError for h36m distortion."""
    return write_text(path, opencv_toml_text(rig), "TOML calibration")
