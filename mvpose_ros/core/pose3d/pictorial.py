"""3D pose from multi-view heatmaps: the pictorial structure model (PSM) and its recursive form (RPSM).

``estimate_psm`` runs, per frame (batched):

1. each map as a few fitted Gaussian peaks (``heatmaps.peaks``), robust triangulation of every joint
   from them (``robust_start``: RANSAC over view pairs) and the frame's 2D noise from its residuals;
2. the PSM (t = 0) solved exactly on a ``bins``^3 grid around the triangulated root, with the unary
   blurred to the grid's bin (``PeakUnary``'s spread);
3. ``passes`` refinement passes (t >= 1) on per-joint ``refine_grid``^3 candidates around the current
   estimate, each pass's unary blurred to its own cell, with a soft limb-length term (Gaussian in the
   length error, tolerance from the priors' spread or a ``LimbTracker``) inside the hard ``epsilon``
   gate; the first pass also offers every joint its robust triangulation as a candidate. The current
   position is always a candidate, so no pass ends with a worse score than it started;
4. a per-joint standard deviation from the curvature of the final objective (``uncertainty``).

``unary="mean"`` keeps the acb2ad8 unary (the mean heatmap value, sampled) for comparison. The
kernels are described in ``max_product``; the unaries in ``peak_unary`` and ``heatmaps.views``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.core.heatmaps.maps import INTERPOLATIONS, SUBPIXEL_METHODS, flush_tiny, torch_threads
from mvpose_ros.core.heatmaps.peaks import find_peaks
from mvpose_ros.core.heatmaps.views import OUTSIDE_POLICIES, HeatmapViews, UnarySampler, usable_views
from mvpose_ros.core.pose3d import compiled
from mvpose_ros.core.pose3d.limb_online import LimbTracker
from mvpose_ros.core.pose3d.max_product import (
    grid_offsets,
    max_product_grid,
    refine_candidates,
    refine_pass,
    refine_tree,
)
from mvpose_ros.core.pose3d.peak_unary import PeakUnary
from mvpose_ros.core.pose3d.robust_start import pixels_per_metre, robust_peaks
from mvpose_ros.core.pose3d.uncertainty import joint_std
from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError

__all__ = ["RpsmConfig", "PsmResult", "estimate_psm", "limb_lengths", "GridSolver", "INTERPOLATIONS", "UNARIES"]

#: Values of ``RpsmConfig.unary``.
UNARIES = ("peaks", "mean")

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
    unary : 'peaks' (default: fitted peaks, robust sum of log-likelihoods, blurred per pass) or 'mean'
    (acb2ad8's mean heatmap value; then outside_policy, unary_floor and the interpolations apply);
    peaks : peaks kept per map; floor : a view's log-likelihood floor (4.5: 3 sigma); width_share : the
    share of a peak's fitted width in its variance; blur : the pass's spread as a share of its candidate
    spacing, projected; soft_limbs : the Gaussian limb-length term (False: only the 0 / -inf gate);
    skip_grid : with refinement passes, a frame whose robust triangulation is already a whole skeleton
    within the limb tolerance starts there instead of on the t = 0 grid (``PsmResult.history[0]`` is then
    that triangulation); the PSM (no passes) always solves its grid. compiled : the numba kernels
    (``pose3d.compiled``) where numba is importable; False: the numpy reference path throughout.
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
    unary: str = "peaks"
    peaks: int = 2
    floor: float = 4.5
    width_share: float = 0.0
    blur: float = 0.5
    soft_limbs: bool = True
    skip_grid: bool = True
    compiled: bool = True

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
            "unary": self.unary in UNARIES,
            "peaks": isinstance(self.peaks, int | np.integer) and 1 <= self.peaks <= 8,
            "floor": np.isfinite(self.floor) and self.floor > 0,
            "width_share": np.isfinite(self.width_share) and self.width_share >= 0,
            "blur": np.isfinite(self.blur) and self.blur >= 0,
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
    no view saw; scores : (F, J) in [0, 1], the views' mean evidence at the final estimate (the mean
    heatmap value for ``unary='mean'``); log_score : (F,) total log score of the last solved pass
    (-inf: no configuration fitted the limbs, the estimate then falls back to the unary argmax / the
    previous pass); root : (F, 3) the cube centre; history : (passes + 1, F, J, 3) the estimate after
    t = 0, 1, ..., passes; std : (F, J) metres, per-axis standard deviation of each joint (NaN where the
    joint is NaN); support : (F, J) views agreeing on each joint (robust triangulation's inliers).
    """

    joints: np.ndarray
    scores: np.ndarray
    log_score: np.ndarray
    root: np.ndarray
    history: np.ndarray
    std: np.ndarray | None = None
    support: np.ndarray | None = None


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
    limb_std: np.ndarray | None
    config: RpsmConfig
    solver: GridSolver
    tracker: LimbTracker | None
    grid_lengths: np.ndarray  # the priors': the t = 0 shells are cached per length


class _MeanUnary:
    """acb2ad8's unary behind ``PeakUnary``'s interface: log of the floored mean heatmap value."""

    def __init__(self, sampler: UnarySampler, config: RpsmConfig) -> None:
        self.sampler, self.config, self.mode = sampler, config, config.interpolation

    def log_score(self, uv: np.ndarray, spread: object = 0.0) -> np.ndarray:
        return _log(self.sampler.mean(uv, self.mode), self.config.unary_floor)


def _psm(p: _Problem, unary, frames: np.ndarray, centre: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, ...]:
    """The PSM (t = 0) on the grid around ``centre`` (B, 3). Returns (joints (B, J, 3), log score (B,))."""
    config, J, n = p.config, p.skeleton.num_joints, p.config.bins
    offsets = grid_offsets(n, config.cube_size)
    uv = p.views.project(centre[:, None, :] + offsets[None], frames)  # (B, V, M, 2)
    log_unary = unary.log_score(uv[:, :, None], config.blur * config.bin_size * scale)
    log_unary = log_unary.astype(np.float32).reshape(len(centre), J, n, n, n)
    bins, score = p.solver(log_unary, p.skeleton, p.grid_lengths, config.epsilon, config.bin_size)
    return centre[:, None, :] + offsets[bins], score


def _consistent(p: _Problem, points: np.ndarray, support: np.ndarray) -> np.ndarray:
    """(B,) the robust triangulation already is a whole skeleton: every joint from >= 2 agreeing views and
    every limb within ``epsilon`` of its length. Such a frame skips the t = 0 grid search (it starts there).
    """
    edges = np.array(p.skeleton.edges, dtype=np.int64).reshape(-1, 2)
    length = np.linalg.norm(points[:, edges[:, 1]] - points[:, edges[:, 0]], axis=-1)  # (B, E)
    with np.errstate(invalid="ignore"):
        fits = np.all(np.abs(length - p.lengths) <= p.config.epsilon, axis=1)
    return fits & np.all(support >= 2, axis=1)


def _refine(p: _Problem, unary, frames: np.ndarray, joints: np.ndarray, score: np.ndarray, scale: np.ndarray,
            start: np.ndarray | None, limb_std: np.ndarray | None) -> tuple[list[np.ndarray], np.ndarray]:
    """The RPSM passes from (B, J, 3) ``joints``. Returns (the estimate after each pass, final log score).

    ``start`` (B, J, 3) adds one candidate per joint to the first pass (NaN: none); the current position
    is always a candidate (the 3x3x3 lattice holds it; the 2x2x2 one gets it added).
    """
    config, (B, J) = p.config, joints.shape[:2]
    fused = _fused_refine(p, unary, frames, joints, score, scale, start, limb_std)
    if fused is not None:
        return fused
    steps, cell = [], config.bin_size  # the t = 0 bin, then halving (see max_product)
    for t in range(config.passes):
        lattice = refine_candidates(config.refine_grid, cell)  # (C, 3)
        cand = joints[:, :, None, :] + lattice  # (B, J, C, 3)
        extra = [joints[:, :, None, :]] if config.refine_grid == 2 else []
        if t == 0 and start is not None:
            extra.append(np.where(np.isfinite(start), start, joints)[:, :, None, :])
        if extra:
            cand = np.concatenate([cand, *extra], axis=2)
        C = cand.shape[2]
        uv = p.views.project(cand.reshape(B, J * C, 3), frames).reshape(B, -1, J, C, 2)
        spacing = cell if config.refine_grid == 3 else cell / 2.0
        if isinstance(unary, _MeanUnary):
            unary.mode = config.refine_interpolation
        log_unary = unary.log_score(uv, config.blur * 0.5 * spacing * scale)
        choice, pass_score = refine_pass(cand, log_unary, p.skeleton, p.lengths, config.epsilon, limb_std,
                                         config.compiled)
        fits = np.isfinite(pass_score)  # no candidate set fits every limb: keep the previous estimate
        chosen = np.take_along_axis(cand, choice[:, :, None, None], axis=2)[:, :, 0]
        joints = np.where(fits[:, None, None], chosen, joints)
        score = np.where(fits, pass_score, score)
        steps.append(joints)
        cell /= 2.0
    return steps, score


def _fused_refine(p: _Problem, unary, frames: np.ndarray, joints: np.ndarray, score: np.ndarray, scale: np.ndarray,
                  start: np.ndarray | None, limb_std: np.ndarray | None) -> tuple[list[np.ndarray], np.ndarray] | None:
    """``_refine`` as one compiled call (``compiled.refine_passes``) where it applies, else None."""
    rig = p.views.compiled_rig
    if not (isinstance(unary, PeakUnary) and unary.compiled and rig is not None and compiled.ready("refine_passes")):
        return None
    config = p.config
    if config.passes == 0:
        return [], score
    cells = config.bin_size / 2.0 ** np.arange(config.passes)
    spacing = cells if config.refine_grid == 3 else cells / 2.0
    spreads = (config.blur * 0.5 * spacing)[:, None, None] * scale[None]  # (T, B, V)
    base = refine_candidates(config.refine_grid, 1.0)
    tree = refine_tree(p.skeleton, p.lengths, config.epsilon)
    affine = None if p.views.identity else p.views.affines(frames)
    start = None if start is None else np.where(np.isfinite(start), start, joints)
    history, score = compiled.refine_passes(joints, start, config.refine_grid == 2, base, cells, spreads, unary, rig,
                                            affine, tree, None if limb_std is None else limb_std[tree.order],
                                            p.skeleton.root, score)
    return list(history), score


def estimate_psm(
    heatmaps: np.ndarray,
    views: HeatmapViews | CameraRig | Sequence[Camera],
    priors: object,
    config: RpsmConfig = RpsmConfig(),
    skeleton: Skeleton = H36M17,
    solver: GridSolver | None = None,
    tracker: LimbTracker | None = None,
) -> PsmResult:
    """Estimate 3D joints from per-view heatmaps with the PSM (``config.passes == 0``) or RPSM.

    heatmaps : (V, J, H, W) or (F, V, J, H, W), J in ``skeleton`` order; a map holding NaN (or with no
    positive value) marks the view as missing for that joint (a whole view missing in a frame: NaN maps
    for all its joints). views : how world points reach the heatmap grids: ``HeatmapViews``, or cameras
    already for the heatmap grid (``Camera.scaled`` / ``with_affine``); per-frame views need F == their
    frame count. priors : ``LimbPriors`` (lengths and spread) or (E,) limb lengths in metres
    (``skeleton.edges`` order). tracker : a ``LimbTracker`` of this person, kept across calls (e.g. by a
    node): each frame's confident triangulations update it first, and its lengths and tolerances replace
    the priors' (frames are then solved one at a time, so a batch equals single-frame calls in order); None:
    a fresh one over this call's frames (with ``soft_limbs``; it restarts where the person changes, see
    ``limb_online``; a single-frame call then gets the priors' lengths, spread at least 6 cm). solver : the t = 0
    solver, default the fast exact ``max_product_grid``; the dense
    reference ``dense_reference.max_product_dense_grid`` plugs in here.
    Returns a ``PsmResult`` (metres). Raises MvposeError on inconsistent shapes or parameters.
    """
    views = _as_views(views)
    if not config.compiled and views.compiled:
        views = replace(views, compiled=False)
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
    lengths = limb_lengths(priors, skeleton)
    if tracker is None and config.soft_limbs and config.unary == "peaks":
        tracker = LimbTracker(priors, skeleton)  # this call's frames: one person's
    limb_std = None
    problem = _Problem(views, skeleton, lengths, limb_std, config, max_product_grid if solver is None else solver,
                       tracker, lengths)
    J = skeleton.num_joints
    history = np.full((config.passes + 1, F, J, 3), np.nan)
    out = PsmResult(history[-1], np.zeros((F, J), np.float32), np.full(F, -np.inf), np.full((F, 3), np.nan), history,
                    np.full((F, J), np.nan), np.zeros((F, J), np.int64))
    # With a tracker, frame by frame: each frame's limbs join the estimate before that frame is solved, so a
    # batch gives exactly what the same frames one call at a time (a node) give with the same tracker. The
    # PSM (no passes) only takes each frame's limb tolerance for its std, so it still solves in batches.
    step = 1 if tracker is not None and config.passes > 0 else config.batch_size
    with torch_threads(config.torch_threads):
        for start in range(0, F, step):
            _estimate_frames(problem, maps, np.arange(start, min(F, start + step)), out)
    out = PsmResult(history[-1], out.scores, out.log_score, out.root, history, out.std, out.support)
    if single:
        out = PsmResult(out.joints[0], out.scores[0], out.log_score[0], out.root[0], history[:, 0], out.std[0],
                        out.support[0])
    return out


def _estimate_frames(p: _Problem, maps: np.ndarray, frames: np.ndarray, out: PsmResult) -> None:
    """Solve the batch ``frames`` of (F, V, J, H, W) ``maps`` and write into the (F, ...) arrays of ``out``."""
    config = p.config
    chunk = maps[frames].astype(np.float32, copy=True)  # cleaned in place
    usable = usable_views(chunk)
    if not np.all(usable):
        chunk[~np.isfinite(chunk)] = 0.0
    if config.unary == "mean":  # sampled maps: denormal tails would slow every sample down
        flush_tiny(chunk)
    peaks = find_peaks(chunk, config.peaks, compiled_ok=config.compiled)
    usable *= (peaks.height[..., 0] > 0).astype(np.float32)  # a map with nothing in it is no evidence
    start = robust_peaks(p.views, frames, peaks, usable, max(chunk.shape[-2:]))
    out.support[frames] = start.support
    root = start.root(p.skeleton.root)
    out.root[frames] = root
    ok = np.all(np.isfinite(root), axis=-1)
    per_frame_std = None  # (B, E): each frame's limb tolerance, where a tracker's batch (the PSM) is solved at once
    if p.tracker is not None:
        if len(frames) == 1:
            p.tracker.update(start.points, start.support)
        else:  # in frame order, each frame's tolerance as after its own update (what single-frame calls give)
            per_frame_std = np.stack([_tracked_std(p.tracker, start.points[i:i + 1], start.support[i:i + 1])
                                      for i in range(len(frames))])
    if not np.any(ok):
        return
    lengths, limb_std = p.lengths, p.limb_std
    if p.tracker is not None:
        estimate = p.tracker.estimate()
        lengths, limb_std = estimate.lengths, (estimate.std if config.soft_limbs else None)
        p = replace(p, lengths=lengths, limb_std=limb_std)
    solved = frames[ok]
    sub = (lambda a: a[ok]) if not np.all(ok) else (lambda a: a)
    chunk, usable = sub(chunk), sub(usable)
    scale = pixels_per_metre(p.views, solved, root[ok])  # (b, V)
    if config.unary == "peaks":
        peaks_ok = type(peaks)(sub(peaks.uv), sub(peaks.height), sub(peaks.width))
        unary = PeakUnary(peaks_ok, usable, np.broadcast_to(sub(start.noise)[:, None], scale.shape),
                          config.floor, config.width_share, config.compiled)
    else:
        unary = _MeanUnary(UnarySampler(chunk, usable, config.outside_policy), config)
    points = sub(start.points)
    joints, score = np.where(np.isfinite(points), points, root[ok][:, None, :]), np.zeros(len(solved))
    skip = config.unary == "peaks" and config.skip_grid and config.passes > 0  # the PSM itself always solves t = 0
    grid = ~_consistent(p, points, sub(start.support)) if skip else None
    if grid is None or np.all(grid):
        joints, score = _psm(p, unary, solved, root[ok], scale)
    elif np.any(grid):
        joints[grid], score[grid] = _psm(p, unary.subset(grid), solved[grid], root[ok][grid], scale[grid])
    steps, score = _refine(p, unary, solved, joints, score, scale, points if config.unary == "peaks" else None,
                           limb_std)
    seen = np.any(usable > 0, axis=1)[:, :, None]  # (b, J, 1): a joint no view saw stays NaN
    history = np.where(seen[None], np.stack([joints, *steps]), np.nan)
    out.history[:, solved], out.log_score[solved] = history, score
    final = np.nan_to_num(history[-1])
    uv = p.views.project(final, solved)[:, :, :, None, :]  # (b, V, J, 1, 2)
    finite = np.all(np.isfinite(history[-1]), axis=-1)
    if config.unary == "peaks":
        out.scores[solved] = np.where(finite, unary.evidence(uv), 0.0)
        if per_frame_std is not None and limb_std is not None:
            limb_std = sub(per_frame_std)
        out.std[solved] = np.where(finite, joint_std(p.views, solved, final, unary, uv[:, :, :, 0], p.skeleton,
                                                     limb_std), np.nan)
    else:
        out.scores[solved] = np.where(finite, unary.sampler.mean(uv, config.refine_interpolation)[..., 0], 0.0)


def _tracked_std(tracker: LimbTracker, points: np.ndarray, support: np.ndarray) -> np.ndarray:
    """(E,) the tracker's limb tolerance once one frame's (1, J, 3) ``points`` have joined it."""
    tracker.update(points, support)
    return tracker.estimate().std
