"""Calibrated pinhole cameras with lens distortion, and rigs of them.

Convention (REP-103, optical frame): x right, y down, z forward;
``x_cam = R @ x_world + t`` with ``t`` in metres. Pixel = K @ distort(x/z, y/z).
Batched arrays keep their leading shape: ``(..., 3)`` points in, ``(..., 2)``
pixels out. NaN in gives NaN out, and so does a point at or behind the camera.

Where the lens model stops: a point at or behind the camera (z <= 0) projects to NaN, and so does one
whose normalized radius is beyond the validity radius (twice the image corners', distorted models only:
the polynomial folds far points back into the image) or beyond ``MAX_NORMALIZED_RADIUS`` (any model: a ray
within 1e-20 rad of the image plane). ``distort`` gives NaN beyond ``MAX_NORMALIZED_RADIUS`` and for
non-finite input, ``undistort`` for a distorted point whose fixed-point iteration runs off past it (it has no
pre-image near the image); so none of them overflows, and each answers NaN rather than a folded pixel.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from mvpose_ros.core.geometry.rotations import quaternion_to_rotation, rotation_to_quaternion
from mvpose_ros.errors import MvposeError

__all__ = ["Camera", "CameraRig", "DISTORTION_MODELS", "MAX_NORMALIZED_RADIUS", "rotation_to_quaternion",
           "quaternion_to_rotation"]

#: Distortion models and the order of their coefficients.
#: ``plumb_bob``: OpenCV / ROS (k1, k2, p1, p2, k3).
#: ``h36m``: Human3.6M's own model (k1, k2, k3, p1, p2) as in its metadata:
#: x_d = x (radial + p1 y + p2 x) + p2 r^2, y_d = y (radial + p1 y + p2 x) + p1 r^2.
#: ``none``: ideal pinhole (no coefficients).
DISTORTION_MODELS = {"none": 0, "plumb_bob": 5, "h36m": 5}

_UNDISTORT_ITERATIONS = 30
#: Undistortion stops early once no point moves by more than this (normalized units: ~1e-12 px).
_UNDISTORT_TOLERANCE = 1e-15
#: Projections beyond this multiple of the image corners' normalized radius are NaN.
_VALID_RADIUS_FACTOR = 2.0
#: Normalized coordinates beyond this (either axis) are outside every model (NaN): the distortion polynomial
#: (degree 7) stays below 1e141 inside it, so it cannot overflow a float64.
MAX_NORMALIZED_RADIUS = 1e20


def _as_matrix(value: object, shape: tuple[int, ...], name: str) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.size != int(np.prod(shape)):
        raise MvposeError(f"camera field '{name}' must have {int(np.prod(shape))} values, got {array.size}")
    array = array.reshape(shape)
    if not np.all(np.isfinite(array)):
        raise MvposeError(f"camera field '{name}' holds non-finite values")
    return array


@dataclass(frozen=True)
class Camera:
    """One calibrated camera: intrinsics K, distortion, and world-to-camera pose (R, t).

    Parameters
    ----------
    K : (3, 3) intrinsic matrix, pixels.
    R : (3, 3) rotation world -> camera optical frame.
    t : (3,) translation world -> camera, metres.
    dist : distortion coefficients in the order of ``dist_model``.
    dist_model : one of ``DISTORTION_MODELS``.
    width, height : image size in pixels.
    name : camera name (e.g. serial); frame_id : its optical frame.

    Raises MvposeError on malformed fields (naming the field).
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int
    dist: np.ndarray = field(default_factory=lambda: np.zeros(0))
    dist_model: str = "none"
    name: str = "camera"
    frame_id: str = ""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "K", _as_matrix(self.K, (3, 3), "K"))
        set_(self, "R", _as_matrix(self.R, (3, 3), "R"))
        set_(self, "t", _as_matrix(self.t, (3,), "t"))
        if self.dist_model not in DISTORTION_MODELS:
            raise MvposeError(
                f"camera '{self.name}': unknown distortion model '{self.dist_model}' "
                f"(known: {', '.join(DISTORTION_MODELS)})"
            )
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        expected = DISTORTION_MODELS[self.dist_model]
        if self.dist_model == "plumb_bob" and dist.size == 8 and not np.any(dist[5:]):
            dist = dist[:5]
        if self.dist_model == "plumb_bob" and dist.size == 4:
            dist = np.concatenate([dist, [0.0]])
        if dist.size != expected and not (self.dist_model == "none" and not np.any(dist)):
            raise MvposeError(
                f"camera '{self.name}': field 'dist' needs {expected} coefficients for "
                f"model '{self.dist_model}', got {dist.size}"
            )
        if not np.all(np.isfinite(dist)):
            raise MvposeError(f"camera '{self.name}': field 'dist' holds non-finite values")
        set_(self, "dist", dist[:expected])
        if self.K[0, 0] <= 0 or self.K[1, 1] <= 0 or self.K[2, 2] != 1.0:
            raise MvposeError(f"camera '{self.name}': field 'K' needs fx, fy > 0 and K[2,2] == 1")
        if not np.allclose(self.R @ self.R.T, np.eye(3), atol=1e-6) or np.linalg.det(self.R) < 0:
            raise MvposeError(f"camera '{self.name}': field 'R' is not a rotation matrix")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise MvposeError(f"camera '{self.name}': image size {self.width}x{self.height} is not positive")
        set_(self, "width", int(self.width))
        set_(self, "height", int(self.height))
        corners = self.pixels_to_normalized(np.array([[0, 0], [self.width, 0], [0, self.height],
                                                      [self.width, self.height]], dtype=np.float64))
        set_(self, "_valid_radius", _VALID_RADIUS_FACTOR * float(np.linalg.norm(corners, axis=-1).max()))
        if not self.frame_id:
            set_(self, "frame_id", f"{self.name}_optical_frame")

    # ----------------------------------------------------------------- geometry
    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates, (3,) metres."""
        return -self.R.T @ self.t

    @property
    def projection_matrix(self) -> np.ndarray:
        """Linear (3, 4) world-to-pixel matrix K [R | t]; ignores distortion."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) camera-frame points."""
        return np.asarray(points, dtype=np.float64) @ self.R.T + self.t

    def camera_to_world(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points -> (..., 3) world points."""
        return (np.asarray(points, dtype=np.float64) - self.t) @ self.R

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Apply lens distortion to (..., 2) normalized image coordinates (NaN beyond ``MAX_NORMALIZED_RADIUS``)."""
        xy = np.asarray(xy, dtype=np.float64)
        if self.dist_model == "none" or not np.any(self.dist):
            return xy.copy()
        return _distort(xy, self.dist_model, self.dist)

    def undistort_normalized(self, xy_distorted: np.ndarray) -> np.ndarray:
        """Invert ``distort`` by fixed-point iteration (as OpenCV does), vectorized; NaN where it diverges."""
        xy_d = np.asarray(xy_distorted, dtype=np.float64)
        if self.dist_model == "none" or not np.any(self.dist):
            return xy_d.copy()
        return _undistort(xy_d, self.dist_model, self.dist)

    def project(self, points: np.ndarray, return_depth: bool = False):
        """Project (..., 3) world points (metres) to (..., 2) pixels through the full model.

        Points at or behind the camera come out NaN, and so do points with distortion far outside
        the field of view (normalized radius beyond twice the image corners'), where the distortion
        polynomial folds back into the image, and points of any model beyond ``MAX_NORMALIZED_RADIUS``.
        With ``return_depth`` also returns the (...) camera-frame depth z in metres.
        """
        with np.errstate(invalid="ignore"):  # inf coordinates: NaN out, as NaN ones
            cam = self.world_to_camera(points)
        z = cam[..., 2]
        # The radius test in camera coordinates (hypot cannot overflow where x / z would): |xy| <= r z.
        limit = self._valid_radius if self.dist_model != "none" else MAX_NORMALIZED_RADIUS
        with np.errstate(invalid="ignore", over="ignore"):
            valid = (z > 0) & (np.hypot(cam[..., 0], cam[..., 1]) <= limit * z)
        xy = np.where(valid[..., None], cam[..., :2], np.nan) / np.where(valid, z, 1.0)[..., None]
        uv = self.normalized_to_pixels(self.distort(xy))
        return (uv, z) if return_depth else uv

    def normalized_to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) normalized (distorted) coordinates -> pixels via K."""
        return _normalized_to_pixels(self.K, np.asarray(xy, dtype=np.float64))

    def pixels_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) pixels -> normalized (still distorted) coordinates via K^-1."""
        return _pixels_to_normalized(self.K, np.asarray(uv, dtype=np.float64))

    def undistort_points(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) observed pixels -> pixels an ideal pinhole with the same K would see."""
        return self.normalized_to_pixels(self.undistort_normalized(self.pixels_to_normalized(uv)))

    def rays(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-project (..., 2) pixels to world rays.

        Returns (origin (3,), directions (..., 3) unit vectors in world).
        """
        xy = self.undistort_normalized(self.pixels_to_normalized(uv))
        d_cam = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        d_world = d_cam @ self.R
        d_world /= np.linalg.norm(d_world, axis=-1, keepdims=True)
        return self.center, d_world

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(...) bool: pixel lies inside the image (pixel centres at integers)."""
        uv = np.asarray(uv, dtype=np.float64)
        u, v = uv[..., 0], uv[..., 1]
        with np.errstate(invalid="ignore"):
            return (
                (u >= -0.5 - margin) & (u <= self.width - 0.5 + margin)
                & (v >= -0.5 - margin) & (v <= self.height - 0.5 + margin)
            )

    # ------------------------------------------------------------- conversions
    @classmethod
    def from_projection_matrix(
        cls, P: np.ndarray, width: int, height: int, name: str = "camera", frame_id: str = ""
    ) -> Camera:
        """Decompose a (3, 4) world-to-pixel matrix into K, R, t (RQ decomposition, no distortion)."""
        P = _as_matrix(P, (3, 4), "P")
        M = P[:, :3]
        if abs(np.linalg.det(M)) < 1e-12:
            raise MvposeError(f"camera '{name}': projection matrix 'P' is singular")
        # RQ via QR of the flipped transpose.
        flip = np.eye(3)[::-1]
        q, r = np.linalg.qr((flip @ M).T)
        K = flip @ r.T @ flip
        R = flip @ q.T
        signs = np.diag(np.sign(np.diag(K)))
        K, R = K @ signs, signs @ R
        scale = K[2, 2]
        t = np.linalg.solve(K, P[:, 3])
        if np.linalg.det(R) < 0:  # P was given with an overall negative scale
            R, t = -R, -t
        return cls(K=K / scale, R=R, t=t, width=width, height=height, name=name, frame_id=frame_id)

    def scaled(self, sx: float, sy: float | None = None) -> Camera:
        """The same camera for an image resized by (sx, sy), e.g. a heatmap grid."""
        sy = sx if sy is None else sy
        S = np.diag([sx, sy, 1.0])
        # Pixel centres stay centres: u' = sx (u + 0.5) - 0.5.
        S[0, 2], S[1, 2] = 0.5 * sx - 0.5, 0.5 * sy - 0.5
        width, height = max(1, round(self.width * sx)), max(1, round(self.height * sy))
        return replace(self, K=S @ self.K, width=width, height=height)

    def with_affine(self, A: np.ndarray, width: int, height: int) -> Camera:
        """The camera seen through a 2x3 pixel affine (crop/resize) into a width x height grid."""
        A = _as_matrix(A, (2, 3), "affine")
        M = np.vstack([A, [0.0, 0.0, 1.0]])
        return replace(self, K=M @ self.K, width=width, height=height)

    def to_camera_info(self) -> dict:
        """sensor_msgs/CameraInfo fields (K, D, R, P, distortion_model, width, height) as plain lists.

        CameraInfo holds no world pose: that lives in the rig file (docs/architecture.md).
        ``R`` here is the rectification rotation (identity: monocular camera).
        """
        model = {"none": "plumb_bob", "plumb_bob": "plumb_bob", "h36m": "h36m"}[self.dist_model]
        D = self.dist.tolist() if self.dist_model != "none" else [0.0] * 5
        P = np.hstack([self.K, np.zeros((3, 1))])
        return {
            "width": self.width,
            "height": self.height,
            "distortion_model": model,
            "d": D,
            "k": self.K.ravel().tolist(),
            "r": np.eye(3).ravel().tolist(),
            "p": P.ravel().tolist(),
            "frame_id": self.frame_id,
        }

    @classmethod
    def from_camera_info(
        cls, info: dict, R: np.ndarray, t: np.ndarray, name: str = "camera", source: str = "CameraInfo"
    ) -> Camera:
        """Camera from CameraInfo fields (lower-case keys as in the ROS 2 message) plus a world pose.

        ``source`` names the topic or file in error messages.
        """
        try:
            width, height = int(info["width"]), int(info["height"])
            K = np.asarray(info["k"], dtype=np.float64)
            D = np.asarray(info.get("d", []), dtype=np.float64)
            model = str(info.get("distortion_model", "") or "plumb_bob")
        except (KeyError, TypeError, ValueError) as exc:
            raise MvposeError(f"{source}: missing or malformed CameraInfo field ({exc})") from exc
        if K.size != 9 or not np.all(np.isfinite(K)) or K.reshape(3, 3)[0, 0] <= 0:
            raise MvposeError(f"{source}: field 'k' must be 9 finite values with fx > 0")
        if model not in DISTORTION_MODELS:
            raise MvposeError(f"{source}: field 'distortion_model' '{model}' is not supported")
        if model == "plumb_bob" and D.size not in (0, 4, 5, 8):
            raise MvposeError(f"{source}: field 'd' has {D.size} values; plumb_bob needs 5")
        if model == "plumb_bob" and D.size == 0:
            model = "none"
        try:
            return cls(K=K, R=R, t=t, width=width, height=height, dist=D, dist_model=model,
                       name=name, frame_id=str(info.get("frame_id", "")))
        except MvposeError as exc:
            raise MvposeError(f"{source}: {exc}") from exc

    def pose_in_world(self) -> tuple[np.ndarray, np.ndarray]:
        """The optical frame's pose in world: (translation (3,), quaternion (x, y, z, w)).

        This is the transform world -> camera frame as tf would publish it.
        """
        return self.center, rotation_to_quaternion(self.R.T)

    @classmethod
    def from_pose_in_world(cls, translation: np.ndarray, quaternion_xyzw: np.ndarray, **kwargs) -> Camera:
        """Inverse of ``pose_in_world``: build a camera from its optical frame's pose in world."""
        R_cam_to_world = quaternion_to_rotation(quaternion_xyzw)
        R = R_cam_to_world.T
        return cls(R=R, t=-R @ np.asarray(translation, dtype=np.float64), **kwargs)


def _normalized_to_pixels(K: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(..., 2) normalized coordinates -> pixels; ``K`` (3, 3) or broadcastable (..., 3, 3)."""
    return np.stack(_pixels_xy(_k_terms(K), xy[..., 0], xy[..., 1]), axis=-1)


def _k_terms(K: np.ndarray) -> tuple[np.ndarray, ...]:
    """(fx, skew, cx, fy, cy) of ``K`` (..., 3, 3), each (...)."""
    return K[..., 0, 0], K[..., 0, 1], K[..., 0, 2], K[..., 1, 1], K[..., 1, 2]


def _pixels_xy(k: tuple[np.ndarray, ...], x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalized (x, y) planes -> pixel (u, v) planes through ``_k_terms``.

    The camera maths works on separate planes: numpy is slow along a trailing axis of 2.
    """
    fx, skew, cx, fy, cy = k
    return fx * x + skew * y + cx, fy * y + cy


def _pixels_to_normalized(K: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(..., 2) pixels -> normalized coordinates via K^-1; ``K`` (3, 3) or broadcastable (..., 3, 3)."""
    y = (uv[..., 1] - K[..., 1, 2]) / K[..., 1, 1]
    x = (uv[..., 0] - K[..., 0, 2] - K[..., 0, 1] * y) / K[..., 0, 0]
    return np.stack([x, y], axis=-1)


def _undistort(xy_d: np.ndarray, model: str, coeffs: np.ndarray) -> np.ndarray:
    """Invert ``_distort`` by fixed-point iteration (as OpenCV does); the one loop cameras and rigs share."""
    c = _coefficients(coeffs)
    xd, yd = _inside_model(xy_d[..., 0], xy_d[..., 1])
    x, y = xd, yd
    for _ in range(_UNDISTORT_ITERATIONS):
        dx, dy = _distort_xy(x, y, model, c)
        step_x, step_y = xd - dx, yd - dy
        x, y = _inside_model(x + step_x, y + step_y)  # a diverging point becomes NaN before it can overflow
        if not (np.any(np.abs(step_x) > _UNDISTORT_TOLERANCE) or np.any(np.abs(step_y) > _UNDISTORT_TOLERANCE)):
            break  # converged (NaN points never block this)
    return np.stack([x, y], axis=-1)


def _inside_model(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) planes with NaN where either coordinate is beyond ``MAX_NORMALIZED_RADIUS`` or not finite."""
    with np.errstate(invalid="ignore"):
        outside = ~((np.abs(x) <= MAX_NORMALIZED_RADIUS) & (np.abs(y) <= MAX_NORMALIZED_RADIUS))
    if not outside.any():
        return x, y
    return np.where(outside, np.nan, x), np.where(outside, np.nan, y)


def _coefficients(coeffs: np.ndarray) -> list[np.ndarray]:
    """The 5 distortion coefficients of (5,) or (..., 5) ``coeffs``, each (...)."""
    return [np.asarray(coeffs)[..., i] for i in range(5)]


def _distort(xy: np.ndarray, model: str, coeffs: np.ndarray) -> np.ndarray:
    """Distort (..., 2) normalized points; ``coeffs`` (5,) or broadcastable (..., 5) in ``model``'s order.

    NaN beyond ``MAX_NORMALIZED_RADIUS`` (and for non-finite points), where the polynomial would overflow.
    """
    return np.stack(_distort_xy(*_inside_model(xy[..., 0], xy[..., 1]), model, _coefficients(coeffs)), axis=-1)


def _distort_xy(x: np.ndarray, y: np.ndarray, model: str, c: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``_distort`` on separate x and y planes, with ``_coefficients``."""
    r2 = x * x + y * y
    if model == "plumb_bob":
        k1, k2, p1, p2, k3 = c
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    else:  # h36m
        k1, k2, k3, p1, p2 = c
        scale = 1 + r2 * (k1 + r2 * (k2 + r2 * k3)) + p1 * y + p2 * x
        xd = x * scale + p2 * r2
        yd = y * scale + p1 * r2
    return xd, yd


@dataclass(frozen=True)
class CameraRig:
    """An ordered set of cameras sharing one fixed world frame (default ``world``)."""

    cameras: tuple[Camera, ...]
    world_frame: str = "world"

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        if not cams:
            raise MvposeError("camera rig has no cameras")
        names = [c.name for c in cams]
        if len(set(names)) != len(names):
            raise MvposeError(f"camera rig has duplicate camera names: {names}")
        object.__setattr__(self, "cameras", cams)

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, key: int | str) -> Camera:
        if isinstance(key, str):
            for cam in self.cameras:
                if cam.name == key:
                    return cam
            raise MvposeError(f"camera rig has no camera named '{key}' (has {self.names})")
        return self.cameras[key]

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    @property
    def projection_matrices(self) -> np.ndarray:
        """(V, 3, 4) linear projection matrices."""
        return np.stack([c.projection_matrix for c in self.cameras])

    def project(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (V, ..., 2) pixels in every camera (full model, as Camera.project).

        All cameras are projected at once: one matmul for the poses, one distortion call per model.
        """
        points = np.asarray(points, dtype=np.float64)
        u, v = self.project_planes(points.reshape(-1, 3))
        return np.stack([u, v], axis=-1).reshape((len(self),) + points.shape[:-1] + (2,))

    def project_planes(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world points -> pixel planes (u, v), each (V, N), NaN where ``project`` gives NaN.

        ``project`` without its final stack, for callers that map the pixels further (heatmap grids).
        """
        p = self._stacked
        with np.errstate(invalid="ignore"):  # inf coordinates: NaN out, as NaN ones
            cam = np.matmul(p["R"], np.asarray(points, dtype=np.float64).T) + p["t"][:, :, None]  # (V, 3, N)
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            x, y = cam[:, 0] / z, cam[:, 1] / z
            r2 = x * x + y * y  # inf where x / z overflowed: fails both tests below
            radius_ok = r2 <= p["valid_radius2"]
        valid = (z > 0) & (radius_ok | (p["undistorted"] & (r2 <= MAX_NORMALIZED_RADIUS ** 2)))
        if not valid.all():
            x, y = np.where(valid, x, np.nan), np.where(valid, y, np.nan)
        for model, (views, coeffs) in p["groups"].items():
            if len(views) == len(self):  # one model for every view: no gather/scatter copies
                x, y = _distort_xy(x, y, model, coeffs)
            else:
                x[views], y[views] = _distort_xy(x[views], y[views], model, coeffs)
        return _pixels_xy(p["k"], x, y)

    def undistort_points(self, uv: np.ndarray) -> np.ndarray:
        """(V, ..., 2) observed pixels of each camera -> ideal-pinhole pixels (as Camera.undistort_points).

        The same fixed-point iterations as the per-camera method, run for all views at once.
        """
        uv = np.asarray(uv, dtype=np.float64)
        if uv.shape[0] != len(self):
            raise MvposeError(f"undistort_points: points of {uv.shape[0]} views for a rig of {len(self)} cameras")
        p, lead = self._stacked, uv.shape[1:-1]
        K = p["K"].reshape((len(self),) + (1,) * len(lead) + (3, 3))
        xy = _pixels_to_normalized(K, uv)
        for model, (views, _) in p["groups"].items():
            xy[views] = _undistort(xy[views], model, p["dist"][views].reshape((len(views),) + (1,) * len(lead) + (5,)))
        return _normalized_to_pixels(K, xy)

    @cached_property
    def _stacked(self) -> dict:
        """Camera parameters stacked over views, grouped by distortion model, for ``project``."""
        groups: dict[str, list[int]] = {}
        for i, c in enumerate(self.cameras):
            if c.dist_model != "none" and np.any(c.dist):
                groups.setdefault(c.dist_model, []).append(i)
        dist = np.stack([c.dist if c.dist.size == 5 else np.zeros(5) for c in self.cameras])
        K = np.stack([c.K for c in self.cameras])
        return {
            "R": np.stack([c.R for c in self.cameras]),
            "t": np.stack([c.t for c in self.cameras]),
            "K": K,
            "k": tuple(term[:, None] for term in _k_terms(K)),  # (V, 1) columns for (V, N) planes
            "dist": dist,
            "valid_radius2": np.array([c._valid_radius for c in self.cameras])[:, None] ** 2,
            "undistorted": np.array([c.dist_model == "none" for c in self.cameras])[:, None],
            "groups": {m: (np.array(v), _coefficients(dist[v][:, None, :])) for m, v in groups.items()},
        }

    @property
    def stacked_parameters(self) -> dict:
        """The per-view arrays ``project_planes`` uses (read-only use: compiled projections mirror it)."""
        return self._stacked

    def subset(self, keys: Iterable[int | str]) -> CameraRig:
        """The rig restricted to the given camera indices or names, in that order."""
        return replace(self, cameras=tuple(self[k] for k in keys))

    def scaled(self, sx: float, sy: float | None = None) -> CameraRig:
        """Every camera rescaled (see Camera.scaled)."""
        return replace(self, cameras=tuple(c.scaled(sx, sy) for c in self.cameras))

    @classmethod
    def from_projection_matrices(cls, P: np.ndarray, image_sizes: Sequence[Sequence[int]]) -> CameraRig:
        """Rig from (V, 3, 4) matrices and (V, 2) width, height."""
        P = np.asarray(P, dtype=np.float64)
        if P.ndim != 3 or P.shape[1:] != (3, 4):
            raise MvposeError(f"field 'projections' must have shape (V, 3, 4), got {P.shape}")
        return cls(tuple(
            Camera.from_projection_matrix(p, int(w), int(h), name=f"cam_{i}")
            for i, (p, (w, h)) in enumerate(zip(P, image_sizes))
        ))
