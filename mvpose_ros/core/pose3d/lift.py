"""Lift multi-view 2D keypoints or heatmaps to 3D: input validation and the three methods behind `mvpose lift`.

Input fields (arrays by name, as in the npz of `mvpose lift`; F frames, V views, J joints):

- ``keypoints_2d`` (F, V, J, 2) pixels, NaN where missing; ``confidences`` (F, V, J), default 1;
- or ``heatmaps`` (F, V, J, H, W) with ``heatmap_to_image`` (F, V, 2, 3) or (V, 2, 3) affines (heatmap
  pixels -> image pixels); without them the heatmaps cover the whole image (needs the image sizes);
- cameras: ``projections`` (V, 3, 4) or (F, V, 3, 4) world -> pixels (no distortion), or ``K`` (V, 3, 3),
  ``dist`` (V, 5; OpenCV k1 k2 p1 p2 k3; optional), ``R`` (V, 3, 3), ``t`` (V, 3), x_cam = R x + t, or a
  ``CameraRig`` given by the caller (e.g. from ``--calibration``, metres), which wins over the fields;
- ``image_sizes`` (V, 2) width, height; optional. They set the cameras' image extent; absent, an image is
  taken as (2 cx, 2 cy) from K. Rendering heatmaps from keypoints does not need them (see below);
- ``keypoints_3d_gt`` (F, J, 3); ``world_unit`` 'm' or 'mm' (default 'm'); ``joint_names`` (default H36M17).

A view missing in a frame is a NaN row: its projection NaN (per-frame projections), its keypoints NaN,
its confidences 0 or its heatmaps NaN; that view is then left out for that frame (a joint seen by fewer
than two views is placed by the skeleton, or NaN). ``lift`` follows the person's own limb lengths
online (``LimbTracker``, fed by each chunk's confident triangulations) and returns a per-joint std. Methods:
``triangulate`` (confidence-weighted DLT of the keypoints, or of the heatmap peaks), ``psm`` and ``rpsm``
(``pictorial.estimate_psm`` with 0 or ``passes`` refinement passes). With keypoints only, psm/rpsm render
per view and frame a square crop around that view's keypoints (side ``crop_margin`` x the larger side of
their bounding box) as ``heatmap_size``^2 Gaussian heatmaps of ``sigma`` heatmap pixels, amplitude = the
confidence; a missing keypoint gives a NaN map (the view is left out for that joint).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.geometry.triangulation import triangulate, triangulate_dlt
from mvpose_ros.core.heatmaps.maps import (
    apply_affine,
    argmax_subpixel,
    crop_affine,
    invert_affine,
    render_gaussians,
    resize_affine,
)
from mvpose_ros.core.heatmaps.views import HeatmapViews
from mvpose_ros.core.pose3d.limb_online import LimbTracker
from mvpose_ros.core.pose3d.pictorial import RpsmConfig, estimate_psm
from mvpose_ros.core.skeleton import H36M17, SKELETONS, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = ["METHODS", "UNITS", "LiftInput", "LiftOptions", "LiftResult", "lift_input", "lift", "render_crops"]

METHODS = ("triangulate", "psm", "rpsm")
#: Metres per world unit.
UNITS = {"m": 1.0, "mm": 1e-3}
_MIN_CROP_PX = 32.0
#: Stands in for a missing view's projection (NaN in the input): finite, never used (the view has no data).
_PLACEHOLDER_P = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0]])


@dataclass(frozen=True)
class LiftInput:
    """Validated input, in metres. Exactly one of ``rig`` / ``projections`` (F or 1, V, 3, 4) is set."""

    skeleton: Skeleton
    unit: str
    rig: CameraRig | None
    projections: np.ndarray | None
    keypoints_2d: np.ndarray | None
    confidences: np.ndarray | None
    heatmaps: np.ndarray | None
    heatmap_to_image: np.ndarray | None
    keypoints_3d_gt: np.ndarray | None

    @property
    def num_frames(self) -> int:
        data = self.keypoints_2d if self.keypoints_2d is not None else self.heatmaps
        return data.shape[0]


@dataclass(frozen=True)
class LiftOptions:
    """How to lift: ``method`` (``METHODS``), the PSM ``config`` (psm forces 0 passes), rendering of keypoints."""

    method: str = "rpsm"
    config: RpsmConfig = RpsmConfig()
    sigma: float = 2.0
    heatmap_size: int = 64
    crop_margin: float = 1.25
    chunk_frames: int = 64


@dataclass(frozen=True)
class LiftResult:
    """keypoints_3d (F, J, 3) metres (NaN where not estimated), scores (F, J), seconds of compute;
    std (F, J) metres, each joint's per-axis standard deviation (psm/rpsm; NaN for triangulate).
    """

    keypoints_3d: np.ndarray
    scores: np.ndarray
    seconds: float
    std: np.ndarray | None = None


def _field(arrays: Mapping[str, np.ndarray], name: str, source: str, ndim: tuple[int, ...], last: tuple = (),
           dtype: type = np.float64) -> np.ndarray | None:
    """The float array ``name`` or None; MvposeError naming it when its rank or trailing shape is wrong."""
    if name not in arrays:
        return None
    try:
        value = np.asarray(arrays[name], dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise MvposeError(f"{source}: field '{name}' is not numeric ({exc})") from exc
    if value.ndim not in ndim or (last and value.shape[value.ndim - len(last):] != last):
        want = " or ".join(f"{d}-d" for d in ndim)
        tail = f" ending in {last}" if last else ""
        raise MvposeError(f"{source}: field '{name}' must be {want}{tail}, got shape {value.shape}")
    return value


def _text(arrays: Mapping[str, np.ndarray], name: str, source: str) -> list[str] | None:
    if name not in arrays:
        return None
    value = np.asarray(arrays[name])
    if value.dtype.kind not in "US":
        raise MvposeError(f"{source}: field '{name}' must hold strings, got dtype {value.dtype}")
    return [str(v) for v in np.atleast_1d(value)]


def _skeleton(names: list[str] | None, num_joints: int, source: str) -> Skeleton:
    if names is None:
        if num_joints != H36M17.num_joints:
            raise MvposeError(f"{source}: field 'joint_names' is needed for {num_joints} joints (default is H36M 17)")
        return H36M17
    for skeleton in SKELETONS.values():
        if list(skeleton.joint_names) == names:
            return skeleton
    raise MvposeError(f"{source}: field 'joint_names' matches no known skeleton ({', '.join(SKELETONS)})")


def _expect(value: np.ndarray | None, shape: tuple[int | None, ...], name: str, source: str) -> None:
    if value is None:
        return
    if value.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, value.shape)):
        want = "(" + ", ".join("?" if s is None else str(s) for s in shape) + ")"
        raise MvposeError(f"{source}: field '{name}' must have shape {want}, got {value.shape}")


def _rig_from_fields(arrays, V: int, scale: float, sizes: np.ndarray | None, source: str) -> CameraRig | None:
    K = _field(arrays, "K", source, (3,), (3, 3))
    R = _field(arrays, "R", source, (3,), (3, 3))
    t = _field(arrays, "t", source, (2,), (3,))
    if K is None and R is None and t is None:
        return None
    if K is None or R is None or t is None:
        missing = [n for n, a in (("K", K), ("R", R), ("t", t)) if a is None]
        raise MvposeError(f"{source}: cameras given as K, R, t lack field(s) {', '.join(repr(m) for m in missing)}")
    dist = _field(arrays, "dist", source, (2,), (5,))
    for name, value in (("K", K), ("R", R), ("t", t), ("dist", dist)):
        _expect(value, (V,) + value.shape[1:] if value is not None else (), name, source)
    cameras = []
    for v in range(V):
        w, h = sizes[v] if sizes is not None else (round(2 * K[v, 0, 2]), round(2 * K[v, 1, 2]))
        try:
            cameras.append(Camera(K=K[v], R=R[v], t=t[v] * scale, width=max(int(w), 1), height=max(int(h), 1),
                                  dist=dist[v] if dist is not None else np.zeros(5), dist_model="plumb_bob",
                                  name=f"cam_{v}"))
        except MvposeError as exc:
            raise MvposeError(f"{source}: view {v}: {exc}") from exc
    return CameraRig(tuple(cameras))


def lift_input(arrays: Mapping[str, np.ndarray], source: str = "input", rig: CameraRig | None = None) -> LiftInput:
    """Validate the fields of the module docstring into a ``LiftInput`` (metres).

    ``source`` names the file in messages; ``rig`` overrides the camera fields. Raises MvposeError naming
    the field at fault: wrong shapes, no 2D input, no cameras, fewer than 2 views, a bad unit.
    """
    unit_text = _text(arrays, "world_unit", source)
    unit = unit_text[0] if unit_text else "m"
    if unit not in UNITS:
        raise MvposeError(f"{source}: field 'world_unit' must be one of {list(UNITS)}, got {unit!r}")
    scale = UNITS[unit]
    keypoints = _field(arrays, "keypoints_2d", source, (4,), (2,))
    heatmaps = _field(arrays, "heatmaps", source, (5,), dtype=np.float32)
    if keypoints is None and heatmaps is None:
        raise MvposeError(f"{source}: needs field 'keypoints_2d' (F, V, J, 2) or 'heatmaps' (F, V, J, H, W)")
    F, V, J = (keypoints if keypoints is not None else heatmaps).shape[:3]
    if heatmaps is not None:
        _expect(heatmaps, (F, V, J, None, None), "heatmaps", source)
        if min(heatmaps.shape[-2:]) < 2:
            raise MvposeError(f"{source}: field 'heatmaps' must be at least 2x2 pixels, got {heatmaps.shape[-2:]}")
    if V < 2:
        raise MvposeError(f"{source}: needs at least 2 views (axis 1 of 'keypoints_2d'/'heatmaps'), got {V}")
    confidences = _field(arrays, "confidences", source, (3,))
    _expect(confidences, (F, V, J), "confidences", source)
    to_image = _field(arrays, "heatmap_to_image", source, (3, 4), (2, 3))
    if to_image is not None:
        to_image = to_image if to_image.ndim == 4 else np.broadcast_to(to_image, (F,) + to_image.shape)
        _expect(to_image, (F, V, 2, 3), "heatmap_to_image", source)
        try:
            invert_affine(to_image)
        except MvposeError as exc:
            raise MvposeError(f"{source}: field 'heatmap_to_image': {exc}") from exc
    sizes = _field(arrays, "image_sizes", source, (2,), (2,))
    _expect(sizes, (V, 2), "image_sizes", source)
    if sizes is not None and (not np.all(np.isfinite(sizes)) or np.any(sizes < 1)):
        raise MvposeError(f"{source}: field 'image_sizes' must be positive widths and heights")
    gt = _field(arrays, "keypoints_3d_gt", source, (3,), (3,))
    _expect(gt, (F, J, 3), "keypoints_3d_gt", source)
    skeleton = _skeleton(_text(arrays, "joint_names", source), J, source)
    projections = None
    if rig is None:
        rig = _rig_from_fields(arrays, V, scale, sizes, source)
    if rig is None:
        P = _field(arrays, "projections", source, (3, 4), (3, 4))
        if P is None:
            raise MvposeError(f"{source}: no cameras: give field 'projections', or 'K', 'R' and 't', or a calibration")
        P = P if P.ndim == 4 else P[None]
        if P.shape[0] not in (1, F) or P.shape[1] != V:
            raise MvposeError(f"{source}: field 'projections' must be (V={V}, 3, 4) or (F={F}, V, 3, 4), "
                              f"got {P.shape}")
        absent = ~np.all(np.isfinite(P), axis=(-2, -1))  # (F or 1, V): that view is out for that frame
        if np.all(absent):
            raise MvposeError(f"{source}: field 'projections' holds no finite camera")
        P = np.where(absent[..., None, None], _PLACEHOLDER_P, P)
        projections = P * np.array([1 / scale, 1 / scale, 1 / scale, 1.0])  # columns of world metres
        keypoints, confidences, heatmaps = _drop_views(np.broadcast_to(absent, (F, V)), keypoints, confidences,
                                                       heatmaps)
    elif len(rig) != V:
        raise MvposeError(f"{source}: the calibration has {len(rig)} cameras but the input has {V} views")
    if heatmaps is not None and confidences is not None:  # a zero (or NaN) confidence: that map is out
        out = ~(np.nan_to_num(confidences) > 0)
        heatmaps = np.where(out[..., None, None], np.float32(np.nan), heatmaps) if np.any(out) else heatmaps
    if heatmaps is not None and to_image is None:
        extents = sizes if sizes is not None else (np.array([[c.width, c.height] for c in rig]) if rig else None)
        if extents is None:
            raise MvposeError(f"{source}: heatmaps need field 'heatmap_to_image' or 'image_sizes'")
        H, W = heatmaps.shape[-2:]
        to_image = np.broadcast_to(
            np.stack([invert_affine(resize_affine((int(w), int(h)), (W, H))) for w, h in extents]), (F, V, 2, 3))
    return LiftInput(skeleton, unit, rig, projections, keypoints, confidences, heatmaps, to_image,
                     None if gt is None else gt * scale)


def _drop_views(absent: np.ndarray, keypoints: np.ndarray | None, confidences: np.ndarray | None,
                heatmaps: np.ndarray | None) -> tuple[np.ndarray | None, ...]:
    """Mark the (F, V) ``absent`` views missing: NaN keypoints, zero confidence, NaN heatmaps."""
    if not np.any(absent):
        return keypoints, confidences, heatmaps
    if keypoints is not None:
        keypoints = np.where(absent[..., None, None], np.nan, keypoints)
    if confidences is not None:
        confidences = np.where(absent[..., None], 0.0, confidences)
    if heatmaps is not None:
        heatmaps = np.where(absent[..., None, None, None], np.float32(np.nan), heatmaps)
    return keypoints, confidences, heatmaps


def render_crops(keypoints: np.ndarray, confidences: np.ndarray | None, size: int, sigma: float,
                 margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian heatmaps in a square crop around each view's keypoints.

    keypoints (F, V, J, 2) pixels; confidences (F, V, J) or None. Returns (heatmaps (F, V, J, size, size)
    float32, NaN for a missing keypoint; image_to_heatmap (F, V, 2, 3)).
    """
    conf = np.ones(keypoints.shape[:-1]) if confidences is None else confidences
    seen = np.all(np.isfinite(keypoints), axis=-1) & np.isfinite(conf) & (conf > 0)  # (F, V, J)
    pts = np.where(seen[..., None], keypoints, np.nan)
    any_seen = np.any(seen, axis=-1)
    with np.errstate(invalid="ignore"):
        lo = np.where(any_seen[..., None], np.nanmin(np.where(seen[..., None], pts, np.inf), axis=2), 0.0)
        hi = np.where(any_seen[..., None], np.nanmax(np.where(seen[..., None], pts, -np.inf), axis=2), 0.0)
    side = np.maximum(margin * np.max(hi - lo, axis=-1), _MIN_CROP_PX)
    to_heatmap = crop_affine((lo + hi) / 2, side, (size, size))
    maps = render_gaussians(apply_affine(to_heatmap, pts), size, size, sigma, np.where(seen, conf, 0.0))
    maps[~seen] = np.nan
    return maps, to_heatmap


def _views(inp: LiftInput, image_to_heatmap: np.ndarray, frames: np.ndarray) -> HeatmapViews:
    if inp.rig is not None:
        return HeatmapViews.from_rig(inp.rig, image_to_heatmap)
    P = inp.projections if inp.projections.shape[0] == 1 else inp.projections[frames]
    return HeatmapViews.from_projections(P, image_to_heatmap)


def _triangulate(inp: LiftInput) -> tuple[np.ndarray, np.ndarray]:
    if inp.keypoints_2d is not None:
        points, conf = inp.keypoints_2d, inp.confidences
    else:
        uv, conf = argmax_subpixel(inp.heatmaps)  # (F, V, J, 2) heatmap pixels, peaks
        points = apply_affine(inp.heatmap_to_image, uv)
    if inp.rig is not None:
        joints = triangulate(points, inp.rig, conf)
    else:
        joints = triangulate_dlt(points, inp.projections, conf)
    weight = np.all(np.isfinite(points), axis=-1) * (1.0 if conf is None else np.nan_to_num(conf))
    used = weight > 0
    scores = np.sum(np.where(used, weight, 0.0), axis=1) / np.maximum(np.sum(used, axis=1), 1)
    return joints, np.where(np.all(np.isfinite(joints), axis=-1), scores, 0.0)


def lift(inp: LiftInput, options: LiftOptions, priors: object) -> LiftResult:
    """Run ``options.method`` on ``inp`` (priors: ``LimbPriors`` or (E,) lengths; unused by triangulate).

    Frames are processed in chunks of ``options.chunk_frames``. Returns a ``LiftResult`` in metres.
    Raises MvposeError on a bad method or option.
    """
    if options.method not in METHODS:
        raise MvposeError(f"option 'method' must be one of {METHODS}, got {options.method!r}")
    start = time.perf_counter()
    F, J = inp.num_frames, inp.skeleton.num_joints
    if options.method == "triangulate":
        joints, scores = _triangulate(inp)
        return LiftResult(joints, scores, time.perf_counter() - start, np.full((F, J), np.nan))
    config = options.config if options.method == "rpsm" else replace(options.config, passes=0)
    joints, scores, std = np.full((F, J, 3), np.nan), np.zeros((F, J)), np.full((F, J), np.nan)
    tracker = LimbTracker(priors, inp.skeleton) if config.soft_limbs else None  # one person, online
    for begin in range(0, F, options.chunk_frames):
        frames = np.arange(begin, min(F, begin + options.chunk_frames))
        if inp.heatmaps is not None:
            maps, to_heatmap = inp.heatmaps[frames], invert_affine(inp.heatmap_to_image[frames])
        else:
            conf = None if inp.confidences is None else inp.confidences[frames]
            maps, to_heatmap = render_crops(inp.keypoints_2d[frames], conf, options.heatmap_size, options.sigma,
                                            options.crop_margin)
        result = estimate_psm(maps, _views(inp, to_heatmap, frames), priors, config, inp.skeleton, tracker=tracker)
        joints[frames], scores[frames], std[frames] = result.joints, result.scores, result.std
    return LiftResult(joints, scores, time.perf_counter() - start, std)
