"""Total Capture ``calibration.cal`` (plain text) as a CameraRig in metres.

Layout, one item per line, whitespace separated::

    N_CAMERAS N_DISTORTION            e.g. "8 1"
    then per camera, 7 lines:
    A B C D                           image bounds (see below)
    fx fy cx cy                       pixels
    k1 [k2 [k3]]                      N_DISTORTION radial coefficients
    r11 r12 r13                       R, row by row
    r21 r22 r23
    r31 r32 r33
    tx ty tz                          metres, x_cam = R x_world + t

Image bounds: the dataset does not document the order of the four integers.
Parsers in circulation read them as ``min_row max_row min_col max_col``, so
that ``0 1079 0 1919`` is a 1920x1080 image. ``bounds_order='auto'`` (the
default) takes whichever of that reading and the transposed one
(``min_col max_col min_row max_row``) puts the principal point closer to the
image centre; for a non-square image with a near-central principal point only
one reading is plausible. Width = max_col - min_col + 1, height likewise; a
non-zero min shifts the principal point (the bounds are a crop window).

Distortion: radial only, on normalized coordinates (x_d = x (1 + k1 r^2 + ...)),
stored as plumb_bob (k1, k2, 0, 0, k3).

World: Total Capture's world is Y up (its calibration is in metres; its
ground-truth positions are in inches). This project's world is Z up:
``z_up=True`` re-expresses the rig in the world rotated by
``TOTALCAPTURE_Z_UP_FROM_Y_UP`` (x stays, new y = -old z, new z = old y).
Apply the same matrix to Total Capture ground truth (after inches -> metres).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpose_ros.core.calibration._fields import camera_or_error, checked_rotation, read_text
from mvpose_ros.core.calibration.rig_edit import change_world
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError

__all__ = ["TOTALCAPTURE_Z_UP_FROM_Y_UP", "BOUNDS_ORDERS", "load_totalcapture", "looks_like_totalcapture"]

#: Rotation taking Total Capture's Y-up world coordinates to a Z-up world: p_zup = A @ p_yup.
TOTALCAPTURE_Z_UP_FROM_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
BOUNDS_ORDERS = ("auto", "rows_first", "cols_first")
_LINES_PER_CAMERA = 7
#: Total Capture rotations are printed with few digits; orthonormal to this tolerance is accepted.
_ROTATION_TOLERANCE = 1e-4


def looks_like_totalcapture(text: str) -> bool:
    """True when the first line is two integers (cameras, distortion coefficients)."""
    first = text.strip().splitlines()[:1]
    tokens = first[0].split() if first else []
    return len(tokens) == 2 and all(token.isdigit() for token in tokens)


def _numbers(line: tuple[int, str], count: int, what: str, source: str) -> np.ndarray:
    number, content = line
    tokens = content.split()
    if len(tokens) != count:
        raise MvposeError(f"{source}: line {number} ({what}) must hold {count} numbers, got {len(tokens)}: {content!r}")
    try:
        values = np.array([float(token) for token in tokens])
    except ValueError as exc:
        raise MvposeError(f"{source}: line {number} ({what}) holds a non-number: {content!r}") from exc
    if not np.all(np.isfinite(values)):
        raise MvposeError(f"{source}: line {number} ({what}) holds non-finite values: {content!r}")
    return values


def _image_window(bounds: np.ndarray, fx_cx: tuple[float, float], where: str, order: str) -> tuple[int, ...]:
    """(width, height, min_col, min_row) from the bounds line under ``order``."""
    if not np.all(bounds == np.round(bounds)) or np.any(bounds < 0):
        raise MvposeError(f"{where}: image bounds {bounds.tolist()} must be non-negative integers")
    a, b, c, d = (int(v) for v in bounds)
    if b < a or d < c:
        raise MvposeError(f"{where}: image bounds {bounds.tolist()} have a max below its min")
    rows_first = (d - c + 1, b - a + 1, c, a)  # width, height, min_col, min_row
    cols_first = (b - a + 1, d - c + 1, a, c)
    if order == "rows_first":
        return rows_first
    if order == "cols_first":
        return cols_first
    cx, cy = fx_cx

    def off_centre(window: tuple[int, ...]) -> float:
        width, height, min_col, min_row = window
        return abs(cx - min_col - (width - 1) / 2) / width + abs(cy - min_row - (height - 1) / 2) / height

    return rows_first if off_centre(rows_first) <= off_centre(cols_first) else cols_first


def load_totalcapture(
    path: str | Path, z_up: bool = False, bounds_order: str = "auto", names: list[str] | None = None
) -> CameraRig:
    """Read a Total Capture ``calibration.cal``.

    Parameters
    ----------
    path : the ``.cal`` file.
    z_up : express the rig in a Z-up world (``TOTALCAPTURE_Z_UP_FROM_Y_UP``); default keeps Y up.
    bounds_order : ``auto``, ``rows_first`` (min_row max_row min_col max_col) or ``cols_first``.
    names : camera names, default ``cam1`` ... ``camN`` (as Total Capture's video files).

    Raises MvposeError naming the file and line for truncated, extra or malformed content.
    """
    source = str(path)
    if bounds_order not in BOUNDS_ORDERS:
        raise MvposeError(f"Total Capture bounds_order must be one of {', '.join(BOUNDS_ORDERS)}, got {bounds_order!r}")
    lines = [(i + 1, line) for i, line in enumerate(read_text(path, "Total Capture calibration").splitlines())
             if line.strip()]
    if not lines:
        raise MvposeError(f"{source}: file is empty")
    header = _numbers(lines[0], 2, "camera count and distortion-coefficient count", source)
    n_cameras, n_dist = int(header[0]), int(header[1])
    if header[0] != n_cameras or header[1] != n_dist or n_cameras < 1 or not 0 <= n_dist <= 3:
        raise MvposeError(
            f"{source}: line {lines[0][0]} must be 'N_CAMERAS N_DISTORTION' with N_CAMERAS >= 1 and "
            f"0 <= N_DISTORTION <= 3, got {lines[0][1]!r}"
        )
    expected = 1 + _LINES_PER_CAMERA * n_cameras
    if len(lines) != expected:
        state = "truncated" if len(lines) < expected else "longer than its header says"
        raise MvposeError(
            f"{source}: file is {state}: header announces {n_cameras} cameras ({expected} non-empty lines), "
            f"found {len(lines)} non-empty lines"
        )
    names = list(names) if names is not None else [f"cam{i + 1}" for i in range(n_cameras)]
    if len(names) != n_cameras:
        raise MvposeError(f"{source}: {len(names)} names given for {n_cameras} cameras")
    cameras = []
    for i, name in enumerate(names):
        block = lines[1 + _LINES_PER_CAMERA * i: 1 + _LINES_PER_CAMERA * (i + 1)]
        where = f"{source}: camera {i + 1} ('{name}')"
        bounds = _numbers(block[0], 4, "image bounds", source)
        fx, fy, cx, cy = _numbers(block[1], 4, "fx fy cx cy", source)
        radial = _numbers(block[2], n_dist, "radial distortion", source) if n_dist else np.zeros(0)
        R = np.stack([_numbers(block[3 + r], 3, f"rotation row {r + 1}", source) for r in range(3)])
        t = _numbers(block[6], 3, "translation (metres)", source)
        width, height, min_col, min_row = _image_window(bounds, (cx, cy), where, bounds_order)
        k = np.concatenate([radial, np.zeros(3 - radial.size)])
        cameras.append(camera_or_error(
            where,
            K=[[fx, 0.0, cx - min_col], [0.0, fy, cy - min_row], [0.0, 0.0, 1.0]],
            R=_orthonormal(checked_rotation(R, f"{where}: rotation", _ROTATION_TOLERANCE)),
            t=t,
            width=width,
            height=height,
            dist=[k[0], k[1], 0.0, 0.0, k[2]] if n_dist else [],
            dist_model="plumb_bob" if n_dist else "none",
            name=name,
        ))
    rig = CameraRig(tuple(cameras))
    return change_world(rig, TOTALCAPTURE_Z_UP_FROM_Y_UP) if z_up else rig


def _orthonormal(R: np.ndarray) -> np.ndarray:
    """The nearest rotation (SVD), so that rounding in the file does not trip Camera's strict check."""
    u, _, vt = np.linalg.svd(R)
    return u @ vt
