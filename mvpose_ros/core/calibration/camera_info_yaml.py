"""ROS camera_info YAML (the camera_calibration_parsers layout): intrinsics only, no pose.

Layout::

    image_width: 1000
    image_height: 1002
    camera_name: "54138969"
    camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
    distortion_model: plumb_bob
    distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}
    rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
    projection_matrix: {rows: 3, cols: 4, data: [...]}

Reading gives intrinsics; a Camera also needs its world pose, taken from a rig
(the camera of the same name) or given as R, t. The rectification and
projection matrices are checked for shape but not used: mvpose projects raw
(distorted) images with K and D. A folder of ``<camera name>.yaml`` files plus
a rig gives a whole rig (see ``load_camera_info_rig``).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from mvpose_ros.core.calibration._fields import integer, number_matrix, parse_yaml, read_text, text, write_text
from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.safe_load import child_path
from mvpose_ros.errors import MvposeError

__all__ = [
    "is_camera_info_dict",
    "load_camera_info_yaml",
    "camera_from_camera_info_yaml",
    "load_camera_info_rig",
    "camera_info_yaml_text",
    "save_camera_info_yaml",
    "save_camera_info_dir",
]

_MATRICES = {
    "camera_matrix": (3, 3),
    "rectification_matrix": (3, 3),
    "projection_matrix": (3, 4),
}


def is_camera_info_dict(data: object) -> bool:
    """True when parsed YAML looks like a camera_info file."""
    return isinstance(data, dict) and "camera_matrix" in data and "image_width" in data


def _matrix(data: dict, key: str, shape: tuple[int, int] | None, source: str) -> np.ndarray:
    where = f"{source}: field '{key}'"
    block = data[key]
    if not isinstance(block, dict) or not all(k in block for k in ("rows", "cols", "data")):
        raise MvposeError(f"{where} must be a mapping with rows, cols and data")
    rows, cols = integer(block["rows"], f"{where}.rows", 0), integer(block["cols"], f"{where}.cols", 0)
    if shape is not None and (rows, cols) != shape:
        raise MvposeError(f"{where} must be {shape[0]}x{shape[1]}, file says {rows}x{cols}")
    values = block["data"]
    if not isinstance(values, list) or len(values) != rows * cols:
        got = len(values) if isinstance(values, list) else type(values).__name__
        raise MvposeError(f"{where}.data must hold rows*cols = {rows * cols} numbers, got {got}")
    return number_matrix(values, (rows * cols,), f"{where}.data")


def load_camera_info_yaml(path: str | Path) -> dict:
    """CameraInfo fields from a camera_info YAML file.

    Returns a dict with the ROS 2 message's lower-case keys (``width``,
    ``height``, ``distortion_model``, ``d``, ``k``, ``r``, ``p``) plus
    ``camera_name`` (empty when absent). Raises MvposeError naming file and field.
    """
    source = str(path)
    data = parse_yaml(read_text(path, "camera_info"), source)
    if not is_camera_info_dict(data):
        raise MvposeError(f"{source}: not a camera_info file (needs image_width, image_height, camera_matrix)")
    if "image_height" not in data:
        raise MvposeError(f"{source}: missing field 'image_height'")
    name = data.get("camera_name")
    info: dict[str, Any] = {
        "width": integer(data["image_width"], f"{source}: field 'image_width'"),
        "height": integer(data["image_height"], f"{source}: field 'image_height'"),
        "camera_name": "" if name in (None, "") else text(name, f"{source}: field 'camera_name'", allow_int=True),
        "distortion_model": text(data.get("distortion_model") or "plumb_bob", f"{source}: field 'distortion_model'"),
    }
    matrices = {key: _matrix(data, key, shape, source) for key, shape in _MATRICES.items() if key in data}
    K = matrices["camera_matrix"]
    info["k"] = K.tolist()
    info["r"] = matrices.get("rectification_matrix", np.eye(3).ravel()).tolist()
    info["p"] = matrices.get("projection_matrix", np.hstack([K.reshape(3, 3), np.zeros((3, 1))]).ravel()).tolist()
    has_d = "distortion_coefficients" in data
    info["d"] = _matrix(data, "distortion_coefficients", None, source).tolist() if has_d else []
    return info


def camera_from_camera_info_yaml(
    path: str | Path,
    R: np.ndarray | None = None,
    t: np.ndarray | None = None,
    pose_rig: CameraRig | None = None,
    name: str | None = None,
) -> Camera:
    """A Camera from a camera_info file plus a world pose.

    The pose is ``R``, ``t`` (world -> camera, metres) or the camera of the same
    name in ``pose_rig`` (whose frame_id is kept too). ``name`` overrides the
    file's ``camera_name`` (default: the file's stem). Raises MvposeError when
    no pose is given or the rig lacks the camera.
    """
    info = load_camera_info_yaml(path)
    name = name or info["camera_name"] or Path(path).stem
    frame_id = ""
    if pose_rig is not None:
        if R is not None or t is not None:
            raise MvposeError(f"{path}: give either a pose rig or R and t, not both")
        if name not in pose_rig.names:
            raise MvposeError(f"{path}: camera '{name}' is not in the pose rig (has {pose_rig.names})")
        pose = pose_rig[name]
        R, t, frame_id = pose.R, pose.t, pose.frame_id
    if R is None or t is None:
        raise MvposeError(
            f"{path}: a camera_info file has no world pose; give a rig file with a camera '{name}' or R and t"
        )
    info["frame_id"] = frame_id
    return Camera.from_camera_info(info, R, t, name=name, source=str(path))


def load_camera_info_rig(folder: str | Path, pose_rig: CameraRig) -> CameraRig:
    """Intrinsics from ``folder/<name>.yaml`` for every camera of ``pose_rig``, poses from the rig.

    Raises MvposeError naming the missing file when a camera has none.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise MvposeError(f"camera_info folder '{folder}' does not exist or is not a folder")
    cameras = []
    for camera in pose_rig:
        path = child_path(folder, camera.name, ".yaml", f"camera name (rig camera {len(cameras)})")
        if not path.is_file():
            raise MvposeError(f"camera_info folder '{folder}' has no file '{path.name}' for camera '{camera.name}'")
        cameras.append(camera_from_camera_info_yaml(path, pose_rig=pose_rig, name=camera.name))
    return replace(pose_rig, cameras=tuple(cameras))


def _block(rows: int, cols: int, values: list) -> dict:
    return {"rows": rows, "cols": cols, "data": [float(v) for v in values]}


class _InfoDumper(yaml.SafeDumper):
    """SafeDumper writing the ``data`` lists on one line, as camera_calibration_parsers does."""


_InfoDumper.add_representer(
    list, lambda dumper, data: dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True)
)


def camera_info_yaml_text(camera: Camera) -> str:
    """The camera's intrinsics in camera_info YAML (an h36m camera keeps model name ``h36m``)."""
    info = camera.to_camera_info()
    data = {
        "image_width": info["width"],
        "image_height": info["height"],
        "camera_name": camera.name,
        "camera_matrix": _block(3, 3, info["k"]),
        "distortion_model": info["distortion_model"],
        "distortion_coefficients": _block(1, len(info["d"]), info["d"]),
        "rectification_matrix": _block(3, 3, info["r"]),
        "projection_matrix": _block(3, 4, info["p"]),
    }
    return yaml.dump(data, Dumper=_InfoDumper, sort_keys=False, width=1000)


def save_camera_info_yaml(camera: Camera, path: str | Path) -> Path:
    """Write one camera_info YAML file; returns its path."""
    return write_text(path, camera_info_yaml_text(camera), "camera_info")


def save_camera_info_dir(rig: CameraRig, folder: str | Path) -> list[Path]:
    """Write ``folder/<name>.yaml`` for every camera (poses are not stored: keep the rig file)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise MvposeError(f"camera_info output '{folder}' exists and is not a folder")
    paths = [child_path(folder, camera.name, ".yaml", f"camera name (rig camera {i})") for i, camera in enumerate(rig)]
    return [save_camera_info_yaml(camera, path) for camera, path in zip(rig, paths)]
