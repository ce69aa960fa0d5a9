"""3D pose from multi-view heatmaps: the pictorial structure model (PSM) and its recursive form (RPSM).

``estimate_psm`` runs, per frame (batched): triangulate the root from its heatmap peaks; solve the
PSM exactly on a ``bins``^3 grid around it (t = 0); then ``passes`` refinement passes on per-joint
``refine_grid``^3 candidates (t >= 1). The model and the fast exact kernels are described in
``pictorial_dp``; the unary and its outside policies in ``heatmap_views``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.geometry.triangulation import triangulate_dlt
from mvpose_ros.core.heatmaps.maps import INTERPOLATIONS, SUBPIXEL_METHODS, argmax_subpixel, flush_tiny, torch_threads
from mvpose_ros.core.heatmaps.views import OUTSIDE_POLICIES, HeatmapViews, UnarySampler, usable_views
from mvpose_ros.core.pose3d.max_product import grid_offsets, max_product_grid, refine_candidates, refine_pass
from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = ["RpsmConfig", "PsmResult", "estimate_psm", "limb_lengths", "GridSolver", "INTERPOLATIONS"]

#: A t = 0 solver: (log_unary (B, J, N, N, N), skeleton, lengths (E,), epsilon, bin_size) -> (bins, score).
GridSolver = Callable[[np.ndarray, Skeleton, np.ndarray, float, float], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class RpsmConfig:
    """Parameters of the PSM / RPSM (lengths in metres).

    bins : grid points per axis at t = 0 (>= 2); cube_size : edge of the cube around the root;
    epsilon : limb-length tolerance of the pairwise term; passes : refinement passes (0: plain PSM);
    refine_grid : 2 (the paper's 2x2x2) or 3 (3x3x3, keeps the current estimate);
    outside_policy : see ``heatmap_views``; unary_floor : the mean heatmap value is floored here
    before the log, so no bin is impossible by its unary alone; batch_size : frames solved at once;
    peak_method : sub-pixel refinement of the root's heatmap peaks (``heatmaps.SUBPIXEL_METHODS``);
    interpolation, refine_interpolation : how heatmaps are sampled at t = 0 and in the refinement
    passes (``heatmaps.INTERPOLATIONS``). A bilinear surface peaks at pixel centres, which leaves ~0.25
    heatmap pixel (9 mm on 64x64 H36M crops) of error however fine the passes get; the cubic modes
    follow a smooth peak to 0.04-0.08 px, so torch's fast bicubic is the default for the passes;
    torch_threads : torch threads while estimating (None: leave as is); 1 avoids OpenMP spin-waits.
    Raises MvposeError naming a bad parameter.
    """

    bins: int = 16
    cube_size: float = 2.0
    epsilon: float = 0.15
    passes: int = 10
    refine_grid: int = 3
    outside_policy: str = "zero"
    unary_floor: float = 1e-6
    batch_size: int = 32
    peak_method: str = "gaussian"
    interpolation: str = "bilinear"
    refine_interpolation: str = "bicubic"
    torch_threads: int | None = 1

    def __post_init__(self) -> None:
        checks = {
            "bins": isinstance(self.bins, int | np.integer) and 2 <= self.bins <= 96,
            "cube_size": np.isfinite(self.cube_size) and self.cube_size > 0,
            "epsilon": np.isfinite(self.epsilon) and self.epsilon >= 0,
            "passes": isinstance(self.passes, int | np.integer) and 0 <= self.passes <= 60,
            "refine_grid": self.refine_grid in (2, 3),
            "outside_policy": self.outside_policy in OUTSIDE_POLICIES,
            "unary_floor": np.isfinite(self.unary_floor) and self.unary_floor > 0,
            "batch_size": isinstance(self.batch_size, int | np.integer) and self.batch_size >= 1,
            "peak_method": self.peak_method in SUBPIXEL_METHODS,
            "interpolation": self.interpolation in INTERPOLATIONS,
            "refine_interpolation": self.refine_interpolation in INTERPOLATIONS,
            "torch_threads": self.torch_threads is None or (isinstance(self.torch_threads, int)
                                                            and self.torch_threads >= 1),
        }
        for name, ok in checks.items():
            if not ok:
                raise MvposeError(f"RPSM parameter '{name}' has an invalid value {getattr(self, name)!r}")

    @property
    def bin_size(self) -> float:
        return self.cube_size / (self.bins - 1)


@dataclass(frozen=True)
class PsmResult:
    """Output of ``estimate_psm``; F is dropped when the input had no frame axis.

    joints : (F, J, 3) metres, NaN for a frame whose root could not be triangulated and for a joint
    no view saw; scores : (F, J) mean heatmap value at the final estimate (the unary, linear scale);
    log_score : (F,) total log score of the last solved pass (-inf: no configuration fitted the limbs,
    the estimate then falls back to the unary argmax / the previous pass); root : (F, 3) the cube centre;
    history : (passes + 1, F, J, 3) the estimate after t = 0, 1, ..., passes.
    """

    joints: np.ndarray
    scores: np.ndarray
    log_score: np.ndarray
    root: np.ndarray
    history: np.ndarray


def limb_lengths(priors: object, skeleton: Skeleton) -> np.ndarray:
    """(E,) limb lengths, metres, from a ``LimbPriors`` (its ``lengths``) or a plain (E,) array."""
    source = getattr(priors, "lengths", priors)
    lengths = np.asarray(source, dtype=np.float64)
    if lengths.shape != (len(skeleton.edges),) or not np.all(np.isfinite(lengths)) or np.any(lengths <= 0):
        raise MvposeError(
            f"limb priors must hold {len(skeleton.edges)} positive lengths for skeleton '{skeleton.name}', "
            f"got shape {lengths.shape}"
        )
    prior_skeleton = getattr(priors, "skeleton", None)
    if prior_skeleton is not None and tuple(prior_skeleton.parents) != tuple(skeleton.parents):
        raise MvposeError(f"limb priors are for skeleton '{prior_skeleton.name}', not '{skeleton.name}'")
    return lengths


def _as_views(views: HeatmapViews | CameraRig | Sequence[Camera]) -> HeatmapViews:
    if isinstance(views, HeatmapViews):
        return views
    if isinstance(views, CameraRig) or (isinstance(views, Sequence) and all(isinstance(c, Camera) for c in views)):
        return HeatmapViews.from_rig(views)
    raise MvposeError(f"argument 'views' must be HeatmapViews, a CameraRig or cameras, got {type(views).__name__}")


def _log(values: np.ndarray, floor: float) -> np.ndarray:
    return np.log(np.maximum(values, np.float32(floor)))


@dataclass(frozen=True)
class _Problem:
    """What every batch of one ``estimate_psm`` call shares."""

    views: HeatmapViews
    skeleton: Skeleton
    lengths: np.ndarray
    config: RpsmConfig
    solver: GridSolver


def _triangulate_peaks(p: _Problem, maps: np.ndarray, usable: np.ndarray, frames: np.ndarray,
                       joints: list[int]) -> np.ndarray:
    """(B, len(joints), 3) peak-weighted DLT of the heatmap argmax of ``joints`` in every view."""
    uv, peak = argmax_subpixel(maps[:, :, joints], p.config.peak_method)  # (B, V, Jr, 2), (B, V, Jr)
    ideal = p.views.ideal_image_points(uv, frames)
    return triangulate_dlt(ideal, p.views.projection_matrices(frames), peak * usable[:, :, joints])


def _root(p: _Problem, maps: np.ndarray, usable: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(B, 3) cube centres: the triangulated root, else the centroid of all triangulated joints, else NaN."""
    root = _triangulate_peaks(p, maps, usable, frames, [p.skeleton.root])[:, 0]
    lost = ~np.all(np.isfinite(root), axis=-1)
    if np.any(lost):
        every = _triangulate_peaks(p, maps[lost], usable[lost], frames[lost], list(range(p.skeleton.num_joints)))
        finite = np.all(np.isfinite(every), axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            root[lost] = np.sum(np.where(finite, every, 0.0), axis=1) / np.sum(finite, axis=1)
    return root


def _psm(p: _Problem, sampler: UnarySampler, frames: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The PSM (t = 0) on the grid around ``centre`` (B, 3). Returns (joints (B, J, 3), log score (B,))."""
    config, J, n = p.config, p.skeleton.num_joints, p.config.bins
    offsets = grid_offsets(n, config.cube_size)
    uv = p.views.project(centre[:, None, :] + offsets[None], frames)  # (B, V, M, 2)
    unary = sampler.mean(uv[:, :, None], config.interpolation)  # (B, J, M)
    log_unary = _log(unary, config.unary_floor).reshape(len(centre), J, n, n, n)
    bins, score = p.solver(log_unary, p.skeleton, p.lengths, config.epsilon, config.bin_size)
    return centre[:, None, :] + offsets[bins], score


def _refine(p: _Problem, sampler: UnarySampler, frames: np.ndarray, joints: np.ndarray,
            score: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """The RPSM passes from (B, J, 3) ``joints``. Returns (the estimate after each pass, final log score)."""
    config, (B, J) = p.config, joints.shape[:2]
    steps, cell = [], config.bin_size  # the t = 0 bin, then halving (see pictorial_dp)
    for _ in range(config.passes):
        offsets = refine_candidates(config.refine_grid, cell)  # (C, 3)
        cand = joints[:, :, None, :] + offsets  # (B, J, C, 3)
        C = cand.shape[2]
        uv = p.views.project(cand.reshape(B, J * C, 3), frames).reshape(B, -1, J, C, 2)
        unary = sampler.mean(uv, config.refine_interpolation)
        choice, pass_score = refine_pass(cand, _log(unary, config.unary_floor), p.skeleton, p.lengths, config.epsilon)
        fits = np.isfinite(pass_score)  # no candidate set fits every limb: keep the previous estimate
        chosen = joints + offsets[choice]  # the same sums as cand's, so the chosen candidates exactly
        joints = np.where(fits[:, None, None], chosen, joints)
        score = np.where(fits, pass_score, score)
        steps.append(joints)
        cell /= 2.0
    return steps, score


def estimate_psm(
    heatmaps: np.ndarray,
    views: HeatmapViews | CameraRig | Sequence[Camera],
    priors: object,
    config: RpsmConfig = RpsmConfig(),
    skeleton: Skeleton = H36M17,
    solver: GridSolver | None = None,
) -> PsmResult:
    """Estimate 3D joints from per-view heatmaps with the PSM (``config.passes == 0``) or RPSM.

    heatmaps : (V, J, H, W) or (F, V, J, H, W), J in ``skeleton`` order; a map holding NaN marks the
    view as missing for that joint (a whole view missing in a frame: NaN maps for all its joints).
    views : how world points reach the heatmap grids: ``HeatmapViews``, or cameras already for the
    heatmap grid (``Camera.scaled`` / ``with_affine``); per-frame views need F == their frame count.
    priors : ``LimbPriors`` or (E,) limb lengths in metres (``skeleton.edges`` order).
    solver : the t = 0 solver, default the fast exact ``pictorial_dp.max_product_grid``; the dense
    reference ``pictorial_dense.max_product_dense_grid`` plugs in here.
    Returns a ``PsmResult`` (metres). Raises MvposeError on inconsistent shapes or parameters.
    """
    views = _as_views(views)
    maps = np.asarray(heatmaps)
    single = maps.ndim == 4
    maps = maps[None] if single else maps
    if maps.ndim != 5 or maps.shape[1] != views.num_views or maps.shape[2] != skeleton.num_joints:
        raise MvposeError(
            f"argument 'heatmaps' must have shape (F, V={views.num_views}, J={skeleton.num_joints}, H, W), "
            f"got {np.asarray(heatmaps).shape}"
        )
    if min(maps.shape[-2:]) < 2:
        raise MvposeError(f"argument 'heatmaps' must be at least 2x2 pixels, got {maps.shape[-1]}x{maps.shape[-2]}")
    F = maps.shape[0]
    if views.num_frames not in (None, F):
        raise MvposeError(f"views are given for {views.num_frames} frames but 'heatmaps' has {F}")
    problem = _Problem(views, skeleton, limb_lengths(priors, skeleton), config,
                       max_product_grid if solver is None else solver)
    J = skeleton.num_joints
    history = np.full((config.passes + 1, F, J, 3), np.nan)
    out = PsmResult(history[-1], np.zeros((F, J), np.float32), np.full(F, -np.inf), np.full((F, 3), np.nan), history)
    with torch_threads(config.torch_threads):
        for start in range(0, F, config.batch_size):
            _estimate_frames(problem, maps, np.arange(start, min(F, start + config.batch_size)), out)
    out = PsmResult(history[-1], out.scores, out.log_score, out.root, history)
    if single:
        out = PsmResult(out.joints[0], out.scores[0], out.log_score[0], out.root[0], history[:, 0])
    return out


def _estimate_frames(p: _Problem, maps: np.ndarray, frames: np.ndarray, out: PsmResult) -> None:
    """Solve the batch ``frames`` of (F, V, J, H, W) ``maps`` and write into the (F, ...) arrays of ``out``."""
    chunk = maps[frames].astype(np.float32, copy=False)  # indexing copies: flushed and cleaned in place
    usable = usable_views(chunk)
    if not np.all(usable):
        chunk[~np.isfinite(chunk)] = 0.0
    flush_tiny(chunk)
    root = _root(p, chunk, usable, frames)
    out.root[frames] = root
    ok = np.all(np.isfinite(root), axis=-1)
    if not np.any(ok):
        return
    solved = frames[ok]
    if not np.all(ok):
        chunk, usable = chunk[ok], usable[ok]
    sampler = UnarySampler(chunk, usable, p.config.outside_policy)
    joints, score = _psm(p, sampler, solved, root[ok])
    steps, score = _refine(p, sampler, solved, joints, score)
    seen = np.any(usable > 0, axis=1)[:, :, None]  # (b, J, 1): a joint no view saw stays NaN
    history = np.stack([np.where(seen, h, np.nan) for h in [joints, *steps]])
    out.history[:, solved], out.log_score[solved] = history, score
    uv = p.views.project(np.nan_to_num(history[-1]), solved)[:, :, :, None, :]  # (b, V, J, 1, 2)
    final = sampler.mean(uv, p.config.refine_interpolation)[..., 0]
    out.scores[solved] = np.where(np.all(np.isfinite(history[-1]), axis=-1), final, 0.0)
