"""Qualisys ``.qca.txt`` calibration (XML) as a CameraRig in metres.

Per ``<camera serial=...>``: ``<transform r11..r33 x y z>`` and ``<intrinsic>``
in sensor sub-pixel units, ``<fov_video left top right bottom>`` in pixels.
Convention (checked on the Pose2Sim demo by triangulating real detections:
median reprojection 17.8 px, every other sign or transpose 86 px or worse):

- M = [[r11, r12, r13], [r21, r22, r23], [r31, r32, r33]] (r_ij in row i);
- R_world_to_cam = diag(1, -1, -1) @ M, t = -R_world_to_cam @ C, C = (x, y, z) mm -> m;
- fx, fy, cx, cy = focalLengthU/V, centerPointU/V divided by 64, minus the
  fov_video left/top offsets (skew is scaled like the focal lengths);
- radialDistortion1..3, tangentalDistortion1..2 -> plumb_bob (k1, k2, p1, p2, k3);
- image size = fov_video (right - left + 1) x (bottom - top + 1).

Inactive cameras (``active="0"``) are skipped unless asked for; a non-zero
``viewrotation`` (a rotated image) is refused rather than guessed at.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from mvpose_ros.core.calibration._fields import camera_or_error, checked_rotation, read_text
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError

__all__ = ["QUALISYS_SUBPIXELS", "load_qualisys", "looks_like_qualisys"]

#: Qualisys intrinsics are in 1/64 pixel.
QUALISYS_SUBPIXELS = 64.0
#: Qualisys rotations carry ~16 digits; orthonormal to this tolerance is accepted (then re-orthonormalized).
_ROTATION_TOLERANCE = 1e-6
_FLIP_YZ = np.diag([1.0, -1.0, -1.0])


def looks_like_qualisys(text: str) -> bool:
    """True when the text is XML whose root element is ``<calibration>`` with cameras."""
    head = text.lstrip()[:2000]
    return head.startswith("<") and "<calibration" in head and "<camera" in text


def _attributes(element: ET.Element | None, tag: str, keys: tuple[str, ...], where: str) -> dict[str, float]:
    if element is None:
        raise MvposeError(f"{where}: missing element <{tag}>")
    values = {}
    for key in keys:
        raw = element.get(key)
        if raw is None:
            raise MvposeError(f"{where}: <{tag}> has no attribute '{key}'")
        try:
            value = float(raw)
        except ValueError as exc:
            raise MvposeError(f"{where}: <{tag}> attribute '{key}' is not a number: {raw!r}") from exc
        if not np.isfinite(value):
            raise MvposeError(f"{where}: <{tag}> attribute '{key}' is not finite: {raw!r}")
        values[key] = value
    return values


def _camera(element: ET.Element, index: int, source: str):
    name = element.get("serial") or f"camera_{index + 1}"
    where = f"{source}: camera '{name}' (<camera> {index + 1})"
    if element.get("viewrotation", "0").strip() not in ("0", "0.0"):
        raise MvposeError(f"{where}: viewrotation={element.get('viewrotation')!r} (rotated images) is not supported")
    fov = _attributes(element.find("fov_video"), "fov_video", ("left", "top", "right", "bottom"), where)
    pose = _attributes(element.find("transform"), "transform",
                       tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)) + ("x", "y", "z"), where)
    intrinsic = element.find("intrinsic")
    k = _attributes(intrinsic, "intrinsic", ("focalLengthU", "focalLengthV", "centerPointU", "centerPointV"), where)
    optional = ("skew", "radialDistortion1", "radialDistortion2", "radialDistortion3",
                "tangentalDistortion1", "tangentalDistortion2")
    extra = _attributes(intrinsic, "intrinsic", tuple(key for key in optional if intrinsic.get(key) is not None), where)
    d = {key: extra.get(key, 0.0) for key in optional}
    M = np.array([[pose[f"r{i}{j}"] for j in (1, 2, 3)] for i in (1, 2, 3)])
    M = checked_rotation(M, f"{where}: <transform> r11..r33", _ROTATION_TOLERANCE)
    u, _, vt = np.linalg.svd(M)
    R = _FLIP_YZ @ (u @ vt)
    centre = np.array([pose["x"], pose["y"], pose["z"]]) / 1000.0
    width, height = fov["right"] - fov["left"] + 1, fov["bottom"] - fov["top"] + 1
    if width < 1 or height < 1 or width != round(width) or height != round(height):
        raise MvposeError(f"{where}: <fov_video> does not span a whole positive number of pixels: {fov}")
    s = QUALISYS_SUBPIXELS
    K = [
        [k["focalLengthU"] / s, d["skew"] / s, k["centerPointU"] / s - fov["left"]],
        [0.0, k["focalLengthV"] / s, k["centerPointV"] / s - fov["top"]],
        [0.0, 0.0, 1.0],
    ]
    dist = [d["radialDistortion1"], d["radialDistortion2"], d["tangentalDistortion1"], d["tangentalDistortion2"],
            d["radialDistortion3"]]
    return camera_or_error(where, K=K, R=R, t=-R @ centre, width=int(width), height=int(height),
                           dist=dist, dist_model="plumb_bob", name=name)


def load_qualisys(path: str | Path, include_inactive: bool = False) -> CameraRig:
    """Read a Qualisys ``.qca.txt`` / ``.xml`` calibration; world Z up, metres.

    Raises MvposeError naming the file, camera and element or attribute for
    malformed XML, missing fields, or a file without (active) cameras.
    """
    source = str(path)
    text = read_text(path, "Qualisys calibration")
    try:
        root = ET.fromstring(text.encode("utf-8"))
    except ET.ParseError as exc:
        raise MvposeError(f"{source}: not valid XML ({exc})") from exc
    if root.tag != "calibration":
        raise MvposeError(f"{source}: root element is <{root.tag}>, expected <calibration>")
    elements = root.findall("./cameras/camera")
    if not elements:
        raise MvposeError(f"{source}: no <cameras>/<camera> elements")
    chosen = [(i, e) for i, e in enumerate(elements) if include_inactive or e.get("active", "1").strip() != "0"]
    if not chosen:
        raise MvposeError(f"{source}: all {len(elements)} cameras are inactive (active=\"0\")")
    return CameraRig(tuple(_camera(element, i, source) for i, element in chosen))
