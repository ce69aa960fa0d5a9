"""Draw a simple articulated body (and box occluders) as a calibrated camera sees it.

Limbs are shaded capsules (three nested thick lines, radius per bone in
metres, scaled by depth), the head is a disc; every primitive is drawn far to
near (painter's algorithm) so nearer parts hide farther ones. Box occluders are
drawn face by face (back faces culled, faces shaded by their normal). A floor
grid on z = 0 gives the scene depth cues. Bones are sampled at a few points so
lens distortion bends them as the camera would.

Visibility (``joint_visibility``) is exact for occluders (the ray from the
camera centre to the joint against every box) and the image border; the body
hiding itself is not modelled.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.skeleton import H36M17, Skeleton

__all__ = ["Occluder", "BodyStyle", "render_view", "joint_visibility", "H36M_BONE_RADII"]

#: Capsule radius (metres) of the bone ending at each H36M17 joint (keyed by child joint name).
H36M_BONE_RADII = {
    "r_hip": 0.075, "r_knee": 0.075, "r_ankle": 0.055, "l_hip": 0.075, "l_knee": 0.075, "l_ankle": 0.055,
    "spine": 0.13, "thorax": 0.14, "neck_nose": 0.055, "head": 0.0,
    "l_shoulder": 0.065, "l_elbow": 0.05, "l_wrist": 0.04, "r_shoulder": 0.065, "r_elbow": 0.05, "r_wrist": 0.04,
}
_SAMPLES_PER_BONE = 4
_SHIFT = 4  # cv2 fixed-point bits: sub-pixel accurate drawing
_FIX = float(1 << _SHIFT)
_MAX_PIXEL = 30000.0  # clip far off-image coordinates so cv2's integers cannot overflow
_BOX_FACES = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]])
_LIGHT = np.array([0.3, -0.4, 0.87])


@dataclass(frozen=True)
class Occluder:
    """An axis-aligned box in the world: centre (3,) and full size (3,), metres."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low corner (3,), high corner (3,))."""
        c, s = np.asarray(self.center, dtype=np.float64), np.asarray(self.size, dtype=np.float64)
        return c - s / 2, c + s / 2

    def corners(self) -> np.ndarray:
        """(8, 3) corners; bit k of the index picks low/high along axis 2 - k."""
        lo, hi = self.bounds
        bits = (np.arange(8)[:, None] >> np.array([2, 1, 0])) & 1
        return np.where(bits == 1, hi, lo)


@dataclass(frozen=True)
class BodyStyle:
    """Colours (RGB) and sizes of the drawn body; radii in metres per bone (child joint name)."""

    left: tuple[int, int, int] = (60, 110, 215)
    right: tuple[int, int, int] = (215, 75, 60)
    centre: tuple[int, int, int] = (205, 180, 120)
    head: tuple[int, int, int] = (230, 195, 165)
    head_radius: float = 0.11
    background: tuple[int, int, int] = (58, 60, 68)
    floor: tuple[int, int, int] = (92, 96, 106)
    occluder: tuple[int, int, int] = (150, 150, 140)


def _fixed(uv: np.ndarray) -> np.ndarray:
    return np.round(np.clip(uv, -_MAX_PIXEL, _MAX_PIXEL) * _FIX).astype(np.int32)


def _bone_colour(skeleton: Skeleton, child: int, style: BodyStyle) -> tuple[int, int, int]:
    name = skeleton.joint_names[child]
    return style.left if name.startswith("l_") else style.right if name.startswith("r_") else style.centre


def _draw_capsule(image: np.ndarray, uv: np.ndarray, radius_px: np.ndarray, colour: Sequence[int]) -> None:
    """Shaded capsule along the (S, 2) polyline ``uv`` with per-sample radii (S,)."""
    base = np.asarray(colour, dtype=np.float64)
    shades = ((0.55, 1.0), (0.8, 0.7), (1.0, 0.35))  # (brightness, fraction of the radius)
    for brightness, fraction in shades:
        tone = tuple(int(v) for v in np.clip(base * brightness + (40 if fraction < 0.5 else 0), 0, 255))
        points = _fixed(uv)
        for k in range(len(uv) - 1):
            thickness = max(1, int(round(2 * fraction * 0.5 * (radius_px[k] + radius_px[k + 1]))))
            cv2.line(image, tuple(points[k]), tuple(points[k + 1]), tone, thickness, cv2.LINE_AA, _SHIFT)


def _draw_floor(image: np.ndarray, camera: Camera, centre: np.ndarray, style: BodyStyle) -> None:
    ticks = np.arange(-3.0, 3.01, 0.5)
    along = np.linspace(-3.0, 3.0, 25)
    gx, gy = np.meshgrid(ticks, along, indexing="ij")  # (T, A)
    lines = np.concatenate([
        np.stack([gx + centre[0], gy + centre[1], np.zeros_like(gx)], axis=-1),
        np.stack([gy + centre[0], gx + centre[1], np.zeros_like(gx)], axis=-1),
    ])  # (2T, A, 3)
    uv = camera.project(lines)
    for line in uv:
        ok = np.isfinite(line).all(axis=1)
        if ok.sum() >= 2:
            cv2.polylines(image, [_fixed(line[ok])], False, style.floor, 1, cv2.LINE_AA, _SHIFT)


def _occluder_faces(camera: Camera, occluder: Occluder, style: BodyStyle) -> list[tuple[float, np.ndarray, tuple]]:
    """(depth, polygon (4, 2) px, colour) of each face of the box that faces the camera."""
    corners = occluder.corners()
    uv, z = camera.project(corners, return_depth=True)
    centre = np.asarray(occluder.center, dtype=np.float64)
    faces = []
    for face in _BOX_FACES:
        quad = corners[face]
        mid = quad.mean(axis=0)
        normal = mid - centre
        normal /= np.linalg.norm(normal)
        if np.dot(camera.center - mid, normal) <= 0 or not np.all(z[face] > 0) or not np.isfinite(uv[face]).all():
            continue
        light = 0.55 + 0.45 * max(0.0, float(np.dot(normal, _LIGHT)))
        colour = tuple(int(v) for v in np.clip(np.asarray(style.occluder) * light, 0, 255))
        faces.append((float(z[face].mean()), uv[face], colour))
    return faces


def _body_primitives(camera: Camera, joints: np.ndarray, skeleton: Skeleton, style: BodyStyle, radii: dict,
                     focal: float, primitives: list) -> None:
    """Append one body's bone capsules and head disc to ``primitives`` as (depth, tie-break, drawer)."""
    edges = np.asarray(skeleton.edges, dtype=np.int64).reshape(-1, 2)
    s = np.linspace(0.0, 1.0, _SAMPLES_PER_BONE + 1)[None, :, None]
    samples = joints[edges[:, 0]][:, None] * (1 - s) + joints[edges[:, 1]][:, None] * s  # (E, S, 3)
    uv, depth = camera.project(samples, return_depth=True)
    for e, (_, child) in enumerate(edges):
        name = skeleton.joint_names[child]
        radius = radii.get(name, 0.05)
        if radius <= 0 or not (np.isfinite(uv[e]).all() and np.all(depth[e] > 0)):
            continue
        primitives.append((float(depth[e].mean()), len(primitives),
                           (uv[e], focal * radius / depth[e], _bone_colour(skeleton, child, style))))
    if "head" in skeleton.joint_names and "neck_nose" in skeleton.joint_names:
        head = 0.5 * (joints[skeleton.index("head")] + joints[skeleton.index("neck_nose")])
        huv, hz = camera.project(head, return_depth=True)
        if np.isfinite(huv).all() and hz > 0:
            primitives.append((float(hz), len(primitives), (huv, focal * style.head_radius / hz, None)))


def render_view(
    camera: Camera,
    joints: np.ndarray,
    skeleton: Skeleton = H36M17,
    occluders: Sequence[Occluder] = (),
    style: BodyStyle | None = None,
    radii: dict[str, float] | None = None,
) -> np.ndarray:
    """Render one view: (H, W, 3) uint8 RGB of the body at ``joints`` (J, 3) world metres, or of several
    bodies (P, J, 3), all parts of all bodies drawn far to near.

    Bones with a NaN or behind-camera end are skipped. ``radii`` maps child joint
    names to capsule radii (default ``H36M_BONE_RADII``; unknown joints get 0.05 m).
    """
    style = style or BodyStyle()
    radii = H36M_BONE_RADII if radii is None else radii
    image = np.empty((camera.height, camera.width, 3), dtype=np.uint8)
    image[:] = style.background
    joints = np.asarray(joints, dtype=np.float64)
    focal = 0.5 * (camera.K[0, 0] + camera.K[1, 1])
    centre = np.nanmean(joints.reshape(-1, 3), axis=0) if np.isfinite(joints).any() else np.zeros(3)
    _draw_floor(image, camera, np.nan_to_num(centre), style)

    primitives: list[tuple[float, int, object]] = []  # (depth, tie-break, drawer)
    for body in joints.reshape(-1, *joints.shape[-2:]):
        _body_primitives(camera, body, skeleton, style, radii, focal, primitives)
    for occluder in occluders:
        for z, quad, colour in _occluder_faces(camera, occluder, style):
            primitives.append((z, len(primitives), (quad, None, colour)))

    for _, _, (points, radius_px, colour) in sorted(primitives, key=lambda p: (-p[0], p[1])):
        if radius_px is None:  # occluder face
            cv2.fillConvexPoly(image, _fixed(points), colour, cv2.LINE_AA, _SHIFT)
            cv2.polylines(image, [_fixed(points)], True, tuple(int(0.7 * v) for v in colour), 1, cv2.LINE_AA, _SHIFT)
        elif colour is None:  # head disc, shaded with a lit offset highlight
            r = float(radius_px)
            centre_px = tuple(_fixed(points))
            cv2.circle(image, centre_px, max(1, int(round(r * _FIX))), tuple(int(0.6 * v) for v in style.head),
                       -1, cv2.LINE_AA, _SHIFT)
            inner = _fixed(points + np.array([-0.2 * r, -0.2 * r]))
            cv2.circle(image, tuple(inner), max(1, int(round(0.7 * r * _FIX))), style.head, -1, cv2.LINE_AA, _SHIFT)
        else:
            _draw_capsule(image, points, radius_px, colour)
    return image


def joint_visibility(rig: CameraRig, joints: np.ndarray, occluders: Sequence[Occluder] = ()) -> tuple:
    """2D ground truth and visibility of (..., J, 3) world joints in every camera.

    Returns (uv (V, ..., J, 2) pixels, visible (V, ..., J) bool): in front of the
    camera, inside its image, and no occluder box on the segment camera -> joint.
    """
    joints = np.asarray(joints, dtype=np.float64)
    uv = rig.project(joints)
    visible = np.stack([cam.in_image(uv[v]) for v, cam in enumerate(rig)]) & np.isfinite(uv).all(axis=-1)
    if occluders:
        centres = np.stack([cam.center for cam in rig]).reshape((len(rig),) + (1,) * (joints.ndim - 1) + (3,))
        d = joints[None] - centres  # (V, ..., J, 3)
        lows = np.stack([o.bounds[0] for o in occluders])  # (B, 3)
        highs = np.stack([o.bounds[1] for o in occluders])
        c, d = centres[..., None, :], d[..., None, :]  # (..., 1, 3) against (B, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lows - c) / d, (highs - c) / d
        # A zero direction component inside the slab never restricts t; outside it always misses.
        inside = (c >= lows) & (c <= highs)
        t_near = np.where(d == 0, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2)).max(axis=-1)
        t_far = np.where(d == 0, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2)).min(axis=-1)
        hit = (t_far >= np.maximum(t_near, 0.0)) & (t_near < 1.0)  # (V, ..., J, B)
        visible &= ~hit.any(axis=-1)
    return uv, visible
