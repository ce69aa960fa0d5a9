"""The native rig file: every camera's intrinsics and world pose in one YAML file, in metres.

CameraInfo carries no pose, so this file is the source of truth for where the
cameras are. Cameras are a list, so their order is the order written::

    world_frame: world
    cameras:
    - name: cam01
      frame_id: cam01_optical_frame
      width: 1088
      height: 1920
      K:
      - [1681.2, 0.0, 533.0]
      - [0.0, 1681.1, 948.1]
      - [0.0, 0.0, 1.0]
      distortion_model: plumb_bob        # none | plumb_bob (k1 k2 p1 p2 k3) | h36m (k1 k2 k3 p1 p2)
      D: [-0.046, 0.14, 0.0006, 0.0007, 0.0]
      R_world_to_cam:                    # x_cam = R_world_to_cam @ x_world + t_world_to_cam
      - [0.55, 0.80, 0.21]
      - [0.43, -0.06, -0.90]
      - [-0.71, 0.59, -0.38]
      t_world_to_cam: [0.52, -0.45, 2.92]  # metres

Floats are written with Python's shortest round-trip repr, so save then load
gives back bit-identical arrays.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from mvpose_ros.core.calibration._fields import (
    camera_or_error,
    checked_rotation,
    integer,
    number_matrix,
    parse_yaml,
    read_text,
    text,
    write_text,
)
from mvpose_ros.core.geometry.camera import DISTORTION_MODELS, Camera, CameraRig
from mvpose_ros.errors import MvposeError

__all__ = ["load_rig_yaml", "save_rig_yaml", "rig_from_dict", "rig_to_dict", "is_rig_dict", "rig_yaml_text"]

_TOP_KEYS = ("world_frame", "cameras")
_REQUIRED = ("name", "width", "height", "K", "R_world_to_cam", "t_world_to_cam")
_OPTIONAL = ("frame_id", "distortion_model", "D")


def is_rig_dict(data: object) -> bool:
    """True when parsed YAML looks like a rig file (a mapping with a ``cameras`` list)."""
    return isinstance(data, dict) and isinstance(data.get("cameras"), list)


def _camera_from_entry(entry: Any, index: int, source: str) -> Camera:
    label = f"{source}: cameras[{index}]"
    if not isinstance(entry, dict):
        raise MvposeError(f"{label} must be a mapping of camera fields, got {type(entry).__name__}")
    if "name" in entry:
        label = f"{source}: camera '{entry['name']}' (cameras[{index}])"
    missing = [key for key in _REQUIRED if key not in entry]
    if missing:
        raise MvposeError(f"{label}: missing field(s) {', '.join(missing)}")
    unknown = sorted(str(key) for key in entry if key not in _REQUIRED + _OPTIONAL)
    if unknown:
        raise MvposeError(f"{label}: unknown field(s) {', '.join(unknown)} (known: {', '.join(_REQUIRED + _OPTIONAL)})")
    name = text(entry["name"], f"{label}: field 'name'", allow_int=True)
    model = entry.get("distortion_model", "none")
    if not isinstance(model, str) or model not in DISTORTION_MODELS:
        raise MvposeError(
            f"{label}: field 'distortion_model' is {model!r}; known: {', '.join(DISTORTION_MODELS)}"
        )
    D = entry.get("D", [])
    n_coefficients = DISTORTION_MODELS[model]
    if not isinstance(D, list) or len(D) != n_coefficients:
        got = len(D) if isinstance(D, list) else type(D).__name__
        raise MvposeError(
            f"{label}: field 'D' must be a list of {n_coefficients} numbers for model '{model}', got {got}"
        )
    K = number_matrix(entry["K"], (3, 3), f"{label}: field 'K'")
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1 or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise MvposeError(f"{label}: field 'K' must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
    R = checked_rotation(
        number_matrix(entry["R_world_to_cam"], (3, 3), f"{label}: field 'R_world_to_cam'"),
        f"{label}: field 'R_world_to_cam'",
    )
    frame_id = entry.get("frame_id", "")
    if "frame_id" in entry:
        frame_id = text(frame_id, f"{label}: field 'frame_id'")
    return camera_or_error(
        label,
        K=K,
        R=R,
        t=number_matrix(entry["t_world_to_cam"], (3,), f"{label}: field 't_world_to_cam'"),
        width=integer(entry["width"], f"{label}: field 'width'"),
        height=integer(entry["height"], f"{label}: field 'height'"),
        dist=number_matrix(D, (n_coefficients,), f"{label}: field 'D'"),
        dist_model=model,
        name=name,
        frame_id=frame_id,
    )


def rig_from_dict(data: Any, source: str = "rig") -> CameraRig:
    """Build a CameraRig from parsed rig YAML; ``source`` names the file in errors.

    Raises MvposeError naming the file, the camera and the field that is wrong.
    """
    if not isinstance(data, dict):
        raise MvposeError(f"{source}: a rig file must be a mapping with 'world_frame' and 'cameras'")
    unknown = sorted(str(key) for key in data if key not in _TOP_KEYS)
    if unknown:
        raise MvposeError(f"{source}: unknown top-level field(s) {', '.join(unknown)} (known: {', '.join(_TOP_KEYS)})")
    world_frame = text(data.get("world_frame", "world"), f"{source}: field 'world_frame'")
    entries = data.get("cameras")
    if not isinstance(entries, list) or not entries:
        raise MvposeError(f"{source}: field 'cameras' must be a non-empty list of cameras")
    cameras = [_camera_from_entry(entry, i, source) for i, entry in enumerate(entries)]
    names = [camera.name for camera in cameras]
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise MvposeError(f"{source}: duplicate camera name(s) {', '.join(duplicates)}")
    return CameraRig(tuple(cameras), world_frame=world_frame)


def _floats(array: np.ndarray) -> list:
    return np.asarray(array, dtype=np.float64).tolist()


def rig_to_dict(rig: CameraRig) -> dict:
    """The rig as plain Python types in the rig-file layout (floats stay float64-exact)."""
    cameras = []
    for camera in rig:
        cameras.append({
            "name": camera.name,
            "frame_id": camera.frame_id,
            "width": int(camera.width),
            "height": int(camera.height),
            "K": _floats(camera.K),
            "distortion_model": camera.dist_model,
            "D": _floats(camera.dist),
            "R_world_to_cam": _floats(camera.R),
            "t_world_to_cam": _floats(camera.t),
        })
    return {"world_frame": rig.world_frame, "cameras": cameras}


class _RigDumper(yaml.SafeDumper):
    """SafeDumper that writes flat lists of numbers on one line (matrix rows, vectors)."""


def _represent_list(dumper: yaml.SafeDumper, data: list) -> yaml.Node:
    flat = all(isinstance(item, (int, float)) and not isinstance(item, bool) for item in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flat)


_RigDumper.add_representer(list, _represent_list)


def rig_yaml_text(rig: CameraRig, header: str | None = None) -> str:
    """The rig file's text; ``header`` lines are written first as ``#`` comments."""
    body = yaml.dump(rig_to_dict(rig), Dumper=_RigDumper, sort_keys=False, default_flow_style=False, width=1000)
    comments = "".join(f"# {line}".rstrip() + "\n" for line in (header or "").splitlines())
    return comments + body


def save_rig_yaml(rig: CameraRig, path: str | Path, header: str | None = None) -> Path:
    """Write ``rig`` as a rig file (parent folders are created); returns the path written."""
    return write_text(path, rig_yaml_text(rig, header), "rig")


def load_rig_yaml(path: str | Path) -> CameraRig:
    """Read a rig file written by ``save_rig_yaml`` (or by hand in the same layout).

    Raises MvposeError naming the file, camera and field for missing, malformed
    or inconsistent content.
    """
    source = str(path)
    return rig_from_dict(parse_yaml(read_text(path, "rig"), source), source)
