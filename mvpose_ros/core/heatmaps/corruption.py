"""Seeded corruption of ground-truth heatmaps: the failure modes of a real 2D detector, reproducibly.

Ground-truth heatmaps (``heatmap_sources.render_ground_truth``) make every 3D method nearly exact, so
they cannot tell triangulation from the PSM. ``render_corrupted`` renders the same Gaussians with what
detectors get wrong: pixel jitter of every peak, an occluded joint (its map left empty) in one view,
the left and right limbs swapped in one view, and a spurious second peak for one joint in one view.

Every draw comes from a generator seeded by (``Corruption.seed``, capture stamp), so a set gets the
same corruption whichever path renders it (offline evaluation or the graph) and in whatever order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.core.heatmaps.grid import heatmap_camera, per_view_joints
from mvpose_ros.core.heatmaps.maps import render_gaussians
from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = ["CORRUPTION_PRESETS", "Corruption", "corruption_preset", "left_right_pairs", "corruption_rng",
           "render_corrupted", "render_points_corrupted"]

#: A spurious peak lands within the person's 2D box grown by this fraction of its size on each side.
_SPURIOUS_MARGIN = 0.25


@dataclass(frozen=True)
class Corruption:
    """What ``render_corrupted`` does to each synchronized set.

    jitter_px : standard deviation of Gaussian noise on every projected joint, heatmap pixels (the grid
    covers the whole image, so it is a fixed fraction of the image whatever its resolution).
    occlude, swap, spurious : probabilities per set of one occluded joint in one view (its map all
    zero), of one view with every left/right joint pair swapped, and of one spurious peak (height
    ``spurious_gain`` x a true peak) for one joint in one view. seed : the stream of draws.
    Raises MvposeError naming a bad field.
    """

    jitter_px: float = 0.0
    occlude: float = 0.0
    swap: float = 0.0
    spurious: float = 0.0
    spurious_gain: float = 1.2
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("occlude", "swap", "spurious"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0.0 <= value <= 1.0):
                raise MvposeError(f"corruption '{name}' must be a probability in [0, 1], got {value!r}")
        for name in ("jitter_px", "spurious_gain"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise MvposeError(f"corruption '{name}' must be a finite number >= 0, got {value!r}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise MvposeError(f"corruption 'seed' must be a non-negative integer, got {self.seed!r}")

    @property
    def active(self) -> bool:
        """Whether any corruption is applied."""
        return self.jitter_px > 0 or self.occlude > 0 or self.swap > 0 or self.spurious > 0

    @classmethod
    def realistic(cls, seed: int = 0) -> Corruption:
        """A detector-like mix: 0.25 px jitter, an occluded joint in 60 % of sets, swaps 25 %, spurious peaks 40 %."""
        return cls(jitter_px=0.25, occlude=0.6, swap=0.25, spurious=0.4, spurious_gain=1.2, seed=seed)

    def as_dict(self) -> dict:
        """The fields, for reports."""
        return asdict(self)


#: Named corruptions (fusion_node's ``corruption`` parameter, ``mvpose eval --corruption``).
CORRUPTION_PRESETS = ("none", "realistic")


def corruption_preset(name: str, seed: int = 0) -> Corruption:
    """The ``Corruption`` named ``name`` (one of ``CORRUPTION_PRESETS``) with draws seeded by ``seed``.

    Raises MvposeError naming the preset for an unknown name.
    """
    if name == "none":
        return Corruption(seed=seed)
    if name == "realistic":
        return Corruption.realistic(seed)
    raise MvposeError(f"corruption preset must be one of {list(CORRUPTION_PRESETS)}, got '{name}'")


def left_right_pairs(skeleton: Skeleton = H36M17) -> np.ndarray:
    """(P, 2) joint indices (left, right) of the skeleton's ``l_*`` / ``r_*`` joint pairs."""
    names = list(skeleton.joint_names)
    pairs = [(j, names.index("r_" + n[2:])) for j, n in enumerate(names)
             if n.startswith("l_") and "r_" + n[2:] in names]
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def corruption_rng(corruption: Corruption, stamp_ns: int) -> np.random.Generator:
    """The generator of one set's draws: depends on the seed and the capture stamp only."""
    return np.random.default_rng([int(corruption.seed), int(stamp_ns) & 0xFFFFFFFFFFFFFFFF])


def render_corrupted(
    joints: np.ndarray,
    cameras: Sequence[Camera],
    grid_size: tuple[int, int],
    sigma: float,
    corruption: Corruption,
    stamp_ns: int,
    skeleton: Skeleton = H36M17,
) -> np.ndarray:
    """Heatmaps of ground-truth ``joints`` (J, 3) or per view (V, J, 3) world metres, corrupted as ``corruption`` says.

    cameras : the V image cameras; grid_size : (width, height) of the heatmap grid covering each
    image (``heatmap_sources.heatmap_camera``); sigma in heatmap pixels; stamp_ns seeds the draws.
    A NaN joint or one behind a camera gives an all-zero map. Returns (V, J, h, w) float32; with no
    corruption active it equals ``heatmap_sources.render_ground_truth`` on the same grids.
    """
    per_view = per_view_joints(joints, len(cameras), skeleton.num_joints)  # (V, J, 3): a view may have its own
    width, height = grid_size
    uv = np.stack([heatmap_camera(camera, width, height).project(j) for camera, j in zip(cameras, per_view)])
    return render_points_corrupted(uv, None, grid_size, sigma, corruption, stamp_ns, skeleton)


def render_points_corrupted(
    uv: np.ndarray,
    amplitude: np.ndarray | None,
    grid_size: tuple[int, int],
    sigma: float,
    corruption: Corruption,
    stamp_ns: int,
    skeleton: Skeleton = H36M17,
) -> np.ndarray:
    """Heatmaps with peaks at ``uv`` (V, J, 2) heatmap pixels of height ``amplitude`` (V, J) (default 1), corrupted.

    E.g. 2D detections mapped onto the grid, amplitude = their confidence. NaN points give all-zero
    maps. Returns (V, J, h, w) float32 (``render_gaussians`` when no corruption is active).
    """
    uv = np.array(uv, dtype=np.float64)
    if uv.ndim != 3 or uv.shape[1:] != (skeleton.num_joints, 2):
        raise MvposeError(f"2D points must be (V, {skeleton.num_joints}, 2), got {uv.shape}")
    width, height = grid_size
    V, J = uv.shape[:2]
    amplitude = np.ones((V, J)) if amplitude is None else np.array(np.broadcast_to(amplitude, (V, J)), np.float64)
    if not corruption.active:
        return render_gaussians(uv, width, height, sigma, amplitude)
    rng = corruption_rng(corruption, stamp_ns)
    uv = uv + rng.normal(size=uv.shape) * corruption.jitter_px
    if rng.random() < corruption.swap:
        pairs = left_right_pairs(skeleton)
        view = rng.integers(V)
        uv[view, pairs[:, 0]], uv[view, pairs[:, 1]] = uv[view, pairs[:, 1]].copy(), uv[view, pairs[:, 0]].copy()
    if rng.random() < corruption.occlude:
        amplitude[rng.integers(V), rng.integers(J)] = 0.0
    maps = render_gaussians(uv, width, height, sigma, amplitude)
    if rng.random() < corruption.spurious:
        view, joint = rng.integers(V), rng.integers(J)
        seen = uv[view][np.all(np.isfinite(uv[view]), axis=-1)]
        if len(seen):
            lo, hi = seen.min(axis=0), seen.max(axis=0)
            pad = _SPURIOUS_MARGIN * (hi - lo)
            spot = rng.uniform(lo - pad, hi + pad)[None]  # (1, 2)
            extra = render_gaussians(spot, width, height, sigma, corruption.spurious_gain)[0]
            maps[view, joint] = np.maximum(maps[view, joint], extra)
    return maps
