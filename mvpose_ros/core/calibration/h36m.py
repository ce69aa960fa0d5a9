"""Human3.6M calibration (the project's ``h36m_cameras.json``) as a CameraRig in metres.

The json's ``conventions`` block fixes the meaning of every number: world in
millimetres with Z up, ``X_cam = R_world_to_cam @ X_world + t_world_to_cam``,
intrinsics shared by all subjects, extrinsics per subject (per session).
Cameras come in H36M's order 54138969, 55011271, 58860488, 60457274 and are
named by serial.

Distortion: ``h36m`` (default) is the dataset's own model, exact against its
ground truth; ``plumb_bob`` is the OpenCV-order approximation the json carries
beside it (about 0.2 px off at most); ``none`` drops distortion.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mvpose_ros.core.calibration._fields import (
    camera_or_error,
    checked_rotation,
    integer,
    number,
    number_matrix,
    parse_json,
    read_text,
)
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError

__all__ = ["H36M_CAMERAS", "H36M_DISTORTIONS", "load_h36m", "h36m_subjects", "is_h36m_dict"]

#: Camera serials in H36M's order (its cameras 1..4).
H36M_CAMERAS = ("54138969", "55011271", "58860488", "60457274")
H36M_DISTORTIONS = ("h36m", "plumb_bob", "none")

#: How far t_world_to_cam may disagree with -R C before the file counts as inconsistent (mm).
_T_CONSISTENCY_MM = 1.0


def is_h36m_dict(data: object) -> bool:
    """True when parsed json has the H36M calibration blocks."""
    return isinstance(data, dict) and all(key in data for key in ("conventions", "intrinsics", "extrinsics"))


def _read(path: str | Path) -> dict:
    source = str(path)
    data = parse_json(read_text(path, "Human3.6M calibration"), source)
    if not is_h36m_dict(data):
        raise MvposeError(f"{source}: not a Human3.6M calibration (needs 'conventions', 'intrinsics', 'extrinsics')")
    conventions = data["conventions"]
    world = str(conventions.get("world_frame", "")) if isinstance(conventions, dict) else ""
    convention = str(conventions.get("R_world_to_cam", "")) if isinstance(conventions, dict) else ""
    if "millimetre" not in world or "R_world_to_cam @ X_world + t_world_to_cam" not in convention:
        raise MvposeError(
            f"{source}: field 'conventions' does not state the expected world (millimetres) and "
            "X_cam = R_world_to_cam @ X_world + t_world_to_cam; refusing to guess units or directions"
        )
    return data


def h36m_subjects(path: str | Path) -> list[str]:
    """The subjects (``S1`` ...) the file has extrinsics for, in file order."""
    return list(_read(path)["extrinsics"])


def _field(block: Any, key: str, where: str) -> Any:
    if not isinstance(block, dict) or key not in block:
        raise MvposeError(f"{where}: missing field '{key}'")
    return block[key]


def _distortion(intrinsics: dict, model: str, where: str) -> np.ndarray:
    if model == "none":
        return np.zeros(0)
    if model == "plumb_bob":
        return number_matrix(_field(intrinsics, "dist_opencv_order_k1k2p1p2k3", where), (5,),
                             f"{where}: field 'dist_opencv_order_k1k2p1p2k3'")
    keys = ("k1", "k2", "k3", "p1", "p2")
    return np.array([number(_field(intrinsics, key, where), f"{where}: field '{key}'") for key in keys])


def load_h36m(path: str | Path, subject: str = "S1", distortion: str = "h36m") -> CameraRig:
    """The four H36M cameras of ``subject`` (``S1`` ... ``S11``), metres, world Z up.

    Parameters
    ----------
    path : the json (``shared/data/cameras/h36m_cameras.json``).
    subject : which session's extrinsics to use.
    distortion : ``h36m`` (exact), ``plumb_bob`` (OpenCV approximation) or ``none``.

    Raises MvposeError naming the file, subject, camera and field for an
    unknown subject, missing fields, or t inconsistent with the camera centre.
    """
    source = str(path)
    if distortion not in H36M_DISTORTIONS:
        raise MvposeError(f"Human3.6M distortion must be one of {', '.join(H36M_DISTORTIONS)}, got {distortion!r}")
    data = _read(path)
    extrinsics = data["extrinsics"]
    if not isinstance(extrinsics, dict):
        raise MvposeError(f"{source}: field 'extrinsics' must be an object of subjects")
    if subject not in extrinsics:
        raise MvposeError(f"{source}: no subject '{subject}' (has {', '.join(extrinsics)})")
    cameras = []
    for serial in H36M_CAMERAS:
        where_k = f"{source}: intrinsics of camera '{serial}'"
        where_e = f"{source}: subject '{subject}' camera '{serial}'"
        intrinsics = _field(data["intrinsics"], serial, f"{source}: field 'intrinsics'")
        pose = _field(extrinsics[subject], serial, f"{source}: subject '{subject}'")
        K = number_matrix(_field(intrinsics, "K", where_k), (3, 3), f"{where_k}: field 'K'")
        R = checked_rotation(
            number_matrix(_field(pose, "R_world_to_cam", where_e), (3, 3), f"{where_e}: field 'R_world_to_cam'"),
            f"{where_e}: field 'R_world_to_cam'",
        )
        t_mm = number_matrix(_field(pose, "t_world_to_cam_mm", where_e), (3,), f"{where_e}: field 't_world_to_cam_mm'")
        if "C_world_mm" in pose:
            C_mm = number_matrix(pose["C_world_mm"], (3,), f"{where_e}: field 'C_world_mm'")
            gap = float(np.abs(t_mm + R @ C_mm).max())
            if gap > _T_CONSISTENCY_MM:
                raise MvposeError(
                    f"{where_e}: fields 't_world_to_cam_mm' and 'C_world_mm' disagree by {gap:.3f} mm "
                    "(t should equal -R C)"
                )
        cameras.append(camera_or_error(
            where_e,
            K=K,
            R=R,
            t=t_mm / 1000.0,
            width=integer(_field(intrinsics, "width", where_k), f"{where_k}: field 'width'"),
            height=integer(_field(intrinsics, "height", where_k), f"{where_k}: field 'height'"),
            dist=_distortion(intrinsics, distortion, where_k),
            dist_model=distortion,
            name=serial,
        ))
    return CameraRig(tuple(cameras))
