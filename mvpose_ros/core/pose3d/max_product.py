"""Exact max-product kernels of the pictorial structure model (PSM) and its recursive refinement (RPSM).

The model (Qiu et al. 2019, section 4, as the project's issue 3 specifies; driven by ``pictorial``):

- root: the root joint is triangulated from the argmax of its heatmaps in every view (peak-weighted DLT);
- t = 0: a cube of edge ``cube_size`` centred there is sampled by ``bins``^3 grid points (corners
  included, bin size b = cube_size / (bins - 1)), shared by all joints. log unary of joint j at a point:
  log of the mean heatmap value over views (``heatmap_views.mean_heatmap``, floored at ``unary_floor``);
  pairwise: 0 when | |x_p - x_c| - L_pc | <= epsilon, else -inf. Exact max-product over the skeleton tree;
- t >= 1: around each joint's estimate a cube of edge s_t (s_1 = b, then halving each pass) holds
  ``refine_grid``^3 candidates (``refine_candidates``); all joints are re-solved jointly on them (exact
  DP on C x C tables per edge). ``refine_grid=2`` is the paper's 2x2x2 (sub-cell centres at +-s_t/4:
  it never keeps the current estimate, and all passes together reach only +-b/2, the t = 0 cell);
  3 is the 3x3x3 lattice at 0, +-s_t/2 (keeps the estimate, reaches +-b: a neighbouring bin too).

Fast messages: on a regular grid the limb constraint depends only on the integer offset between bins,
so the message to a parent is a max of the child's score volume over a spherical shell of offsets.
The shell is split into runs along z; a run of length l is one slice of a sliding-window max table
W_l (built once per l with one np.maximum each), so each run costs one np.maximum over the batch
(on the flattened padded volume, where a 3D offset is one contiguous slice).
Exact: no candidate pruning. Backtracking re-evaluates the child's shell at the chosen parent bin.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mvpose_ros.core.pose3d.compiled import ready, refine_dp
from mvpose_ros.core.skeleton import Skeleton
from mvpose_ros.errors import MvposeError

__all__ = ["limb_shell", "max_product_grid", "grid_offsets", "refine_candidates", "refine_pass", "refine_tree"]


@lru_cache(maxsize=256)
def limb_shell(bin_size: float, length: float, epsilon: float) -> np.ndarray:
    """(K, 3) integer bin offsets d with | b |d| - length | <= epsilon, in lexicographic order."""
    radius = int(np.floor((length + epsilon) / bin_size)) + 1
    r = np.arange(-radius, radius + 1)
    d = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
    dist = bin_size * np.sqrt(np.sum(d * d, axis=-1))
    offsets = d[np.abs(dist - length) <= epsilon]
    offsets.setflags(write=False)
    return offsets


@dataclass(frozen=True)
class _ShellRuns:
    """A shell as runs along z: (dx, dy, z_start, run_length) per run, and its padding radius."""

    radius: int
    runs: tuple[tuple[int, int, int, int], ...]
    lengths: tuple[int, ...]


@lru_cache(maxsize=256)
def _shell_runs(bin_size: float, length: float, epsilon: float) -> _ShellRuns:
    offsets = limb_shell(bin_size, length, epsilon)
    if len(offsets) == 0:
        return _ShellRuns(0, (), ())
    radius = int(np.max(np.abs(offsets)))
    runs = []
    # Offsets are lexicographic, so each (dx, dy) column is a sorted block of dz values.
    keys = offsets[:, 0] * 100000 + offsets[:, 1]
    starts = np.flatnonzero(np.r_[True, (np.diff(keys) != 0) | (np.diff(offsets[:, 2]) != 1)])
    ends = np.r_[starts[1:], len(offsets)]
    for s, e in zip(starts, ends):
        runs.append((int(offsets[s, 0]), int(offsets[s, 1]), int(offsets[s, 2]), int(e - s)))
    return _ShellRuns(radius, tuple(runs), tuple(sorted({r[3] for r in runs})))


def _shell_max(score: np.ndarray, shell: _ShellRuns) -> tuple[np.ndarray, np.ndarray]:
    """out[b, x] = max over shell offsets d of score[b, x + d] (-inf off the grid). score: (B, N, N, N).

    Returns (out (B, N, N, N), the -inf padded score flattened (B, (N + 2 radius)^3), for backtracking).

    Works on the padded volume flattened: a bin offset is then one flat offset, so every run is a max
    over one contiguous slice (about twice as fast as strided 3D slices). The slices run over padded
    rows too; those entries are dropped, and the padding (>= the shell radius) keeps every read of an
    interior bin inside its own row.
    """
    B, N = score.shape[0], score.shape[1]
    if not shell.runs:
        return np.full(score.shape, -np.inf, dtype=score.dtype), np.full((B, 0), -np.inf, dtype=score.dtype)
    r = shell.radius
    P = N + 2 * r
    padded = np.full((B, P, P, P), -np.inf, dtype=score.dtype)
    padded[:, r:r + N, r:r + N, r:r + N] = score
    flat = padded.reshape(B, -1)
    origin = (r * P + r) * P + r  # flat index of interior bin (0, 0, 0)
    span = (N - 1) * P * P + (N - 1) * P + N  # interior bins (0, 0, 0) .. (N-1, N-1, N-1)
    windows = {1: flat}
    current = flat
    for length in range(2, shell.lengths[-1] + 1):  # W_l[i] = max(flat[i : i + l])
        current = np.maximum(current[:, :-1], flat[:, length - 1:])
        if length in shell.lengths:
            windows[length] = current
    out = np.full((B, N * P * P), -np.inf, dtype=score.dtype)
    target = out[:, :span]
    for dx, dy, dz, length in shell.runs:
        start = origin + (dx * P + dy) * P + dz
        np.maximum(target, windows[length][:, start:start + span], out=target)
    return out.reshape(B, N, P, P)[:, :, :N, :N], flat


def _edge_lengths(skeleton: Skeleton, lengths: np.ndarray) -> dict[int, float]:
    """Child joint -> prior length of its edge to the parent."""
    return {c: float(lengths[e]) for e, (_, c) in enumerate(skeleton.edges)}


def max_product_grid(
    log_unary: np.ndarray, skeleton: Skeleton, lengths: np.ndarray, epsilon: float, bin_size: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact max-product over a tree on a shared N^3 grid with 0/-inf shell pairwise terms.

    log_unary : (B, J, N, N, N) scores (float32 or float64; -inf allowed), flat bin index
    (i * N + j) * N + k for grid offsets (i, j, k); lengths : (E,) limb lengths in ``skeleton.edges``
    order, same unit as ``bin_size``; epsilon : tolerance on the limb length.
    Returns (bins (B, J) flat indices, score (B,) the max total); score is -inf where no
    configuration satisfies every limb (bins then come from the unary alone).
    """
    B, J, N = log_unary.shape[0], log_unary.shape[1], log_unary.shape[2]
    edge_len = _edge_lengths(skeleton, lengths)
    root = skeleton.root
    totals: dict[int, np.ndarray] = {}
    messages: dict[int, np.ndarray] = {}
    padded: dict[int, np.ndarray] = {}
    for j in reversed(skeleton.topological_order):
        total = log_unary[:, j].copy()
        for c in skeleton.children(j):
            total += messages.pop(c)
        totals[j] = total
        if j != root:
            messages[j], padded[j] = _shell_max(total, _shell_runs(bin_size, edge_len[j], epsilon))
    bins = np.zeros((B, J), dtype=np.int64)
    root_total = totals[root].reshape(B, -1)
    bins[:, root] = np.argmax(root_total, axis=1)
    score = root_total[np.arange(B), bins[:, root]]
    for j in skeleton.topological_order[1:]:  # each child's best bin on its shell around the parent's
        offsets = limb_shell(bin_size, edge_len[j], epsilon)
        if not len(offsets):
            continue
        r = _shell_runs(bin_size, edge_len[j], epsilon).radius
        P = N + 2 * r
        parent = np.stack(np.unravel_index(bins[:, skeleton.parents[j]], (N, N, N)), axis=-1)  # (B, 3)
        at = ((parent[:, 0] + r) * P + parent[:, 1] + r) * P + parent[:, 2] + r  # in the padded volume
        steps = (offsets[:, 0] * P + offsets[:, 1]) * P + offsets[:, 2]
        best = np.argmax(np.take_along_axis(padded[j], at[:, None] + steps[None], axis=1), axis=1)
        child = np.clip(parent + offsets[best], 0, N - 1)  # off the grid only where nothing fits (score -inf)
        bins[:, j] = (child[:, 0] * N + child[:, 1]) * N + child[:, 2]
    infeasible = ~np.isfinite(score)
    if np.any(infeasible):
        bins[infeasible] = np.argmax(log_unary[infeasible].reshape(int(infeasible.sum()), J, -1), axis=-1)
    return bins, score


def grid_offsets(bins: int, cube_size: float) -> np.ndarray:
    """(bins^3, 3) grid point offsets from the cube's centre point, metres, in flat-index order.

    Offsets are (i - bins // 2) * b, b = cube_size / (bins - 1): the centre (the triangulated root) is
    always a grid point. For even ``bins`` the cube is thus shifted by half a bin towards -x, -y, -z;
    a symmetric even grid would put the root half a bin diagonal (b * sqrt(3) / 2, 115 mm at 16^3)
    from its nearest bin.
    """
    r = (np.arange(bins) - bins // 2) * (cube_size / (bins - 1))
    return np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)


@lru_cache(maxsize=256)
def refine_candidates(grid: int, edge: float) -> np.ndarray:
    """(grid^3, 3) candidate offsets of one refinement pass over a cube of edge ``edge`` (metres).

    grid 2: the centres of the cube's 2x2x2 sub-cells (+-edge/4; the paper's grid, never offset 0);
    grid 3: the cube's 3x3x3 corner lattice (0, +-edge/2; keeps the current estimate). Each pass halves
    the edge, so the offsets of all passes sum to at most edge/2 (grid 2) or edge (grid 3) per axis.
    """
    if grid == 2:
        r = np.array([-0.25, 0.25]) * edge
    elif grid == 3:
        r = np.array([-0.5, 0.0, 0.5]) * edge
    else:
        raise MvposeError(f"RPSM parameter 'refine_grid' must be 2 or 3, got {grid!r}")
    offsets = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
    offsets.setflags(write=False)  # cached: every pass of every frame shares it
    return offsets


@dataclass(frozen=True)
class _RefineTree:
    """The skeleton's edges sorted by tree depth, deepest first, so each depth is a slice (no fancy copies).

    parents, children : (E,) joints of the sorted edges; levels : (start, stop, children, parents,
    parents unique) per depth (edges of one depth are independent); lo2, hi2 : (E, 1, 1) squared
    bounds of the limb lengths that fit; order : sorted edge -> ``skeleton.edges`` index; length : (E,)
    sorted lengths.
    """

    parents: np.ndarray
    children: np.ndarray
    levels: tuple[tuple[int, int, np.ndarray, np.ndarray, bool], ...]
    lo2: np.ndarray
    hi2: np.ndarray
    order: np.ndarray
    length: np.ndarray


@lru_cache(maxsize=16)
def _tree_structure(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple]:
    """(order, parents, children, levels) of the skeleton's edges sorted deepest first (cached per skeleton)."""
    depth = np.zeros(skeleton.num_joints, dtype=np.int64)
    for j in skeleton.topological_order[1:]:
        depth[j] = depth[skeleton.parents[j]] + 1
    edges = np.array(skeleton.edges, dtype=np.int64).reshape(-1, 2)
    order = np.argsort(-depth[edges[:, 1]], kind="stable")
    edges = edges[order]
    levels, start = [], 0
    for d in range(int(depth.max()), 0, -1):
        stop = start + int(np.count_nonzero(depth[edges[:, 1]] == d))
        parents = edges[start:stop, 0]
        levels.append((start, stop, edges[start:stop, 1], parents, len(set(parents.tolist())) == len(parents)))
        start = stop
    return order, np.ascontiguousarray(edges[:, 0]), np.ascontiguousarray(edges[:, 1]), tuple(levels)


def _refine_tree(skeleton: Skeleton, lengths: tuple[float, ...], epsilon: float) -> _RefineTree:
    order, parents, children, levels = _tree_structure(skeleton)
    length = np.asarray(lengths, dtype=np.float64)[order]
    lo = np.maximum(length - epsilon, 0.0)[:, None, None]
    hi = (length + epsilon)[:, None, None]
    return _RefineTree(parents, children, levels, lo * lo, hi * hi, order, length)


def refine_tree(skeleton: Skeleton, lengths: np.ndarray, epsilon: float) -> _RefineTree:
    """The skeleton's edges sorted deepest first (cached per skeleton) with these lengths' bounds."""
    return _refine_tree(skeleton, tuple(np.asarray(lengths, dtype=np.float64).tolist()), float(epsilon))


def refine_pass(
    candidates: np.ndarray, log_unary: np.ndarray, skeleton: Skeleton, lengths: np.ndarray, epsilon: float,
    limb_std: np.ndarray | None = None, compiled: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact max-product when every joint has its own C candidate positions (one RPSM pass).

    The edges of one tree depth are solved together as (B, E, C, C) tables, deepest first.
    candidates : (B, J, C, 3) metres; log_unary : (B, J, C); lengths : (E,) in edge order.
    limb_std : (E,) metres or None; when given, a pair that fits also scores
    -(|x_p - x_c| - L)^2 / (2 limb_std^2) (the soft limb term), else 0. compiled : use the numba kernel
    (``compiled.refine_dp``, same arithmetic) when numba is importable; False: this numpy reference.
    Returns (choice (B, J) candidate indices, score (B,)); score -inf where no choice fits every limb.
    """
    tree = _refine_tree(skeleton, tuple(np.asarray(lengths, dtype=np.float64).tolist()), float(epsilon))
    sorted_std = None if limb_std is None else np.asarray(limb_std, dtype=np.float64)[tree.order]
    if compiled and ready("refine_dp"):
        return refine_dp(candidates, log_unary, tree.parents, tree.children, tree.lo2.ravel(), tree.hi2.ravel(),
                         tree.length, sorted_std, skeleton.root)
    B, J, C = log_unary.shape
    totals = np.array(log_unary, dtype=np.float64)
    best = np.zeros((B, len(tree.parents), C), dtype=np.int64)  # per sorted edge: the child's best per parent choice
    pa, ch = tree.parents, tree.children
    # Which candidate pairs fit each limb, for all edges at once (the levels below only slice them).
    diff = candidates[:, pa, :, None, :] - candidates[:, ch, None, :, :]  # (B, E, Cp, Cc, 3)
    d2 = diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1] + diff[..., 2] * diff[..., 2]
    fits = (d2 >= tree.lo2) & (d2 <= tree.hi2)
    if sorted_std is not None:
        q = (np.sqrt(d2) - tree.length[:, None, None]) / sorted_std[:, None, None]
        pair = np.where(fits, -0.5 * (q * q), -np.inf)
    for start, stop, children, parents, unique in tree.levels:
        if limb_std is None:
            table = np.where(fits[:, start:stop], totals[:, children, None, :], -np.inf)
        else:
            table = pair[:, start:stop] + totals[:, children, None, :]
        best[:, start:stop] = np.argmax(table, axis=-1)  # (B, E, Cp)
        if unique:
            totals[:, parents] += np.max(table, axis=-1)
        else:
            np.add.at(totals, (slice(None), parents), np.max(table, axis=-1))
    choice = np.zeros((B, J), dtype=np.int64)
    root = skeleton.root
    batch = np.arange(B)
    choice[:, root] = np.argmax(totals[:, root], axis=1)
    score = totals[batch, root, choice[:, root]]
    for start, stop, children, parents, _ in reversed(tree.levels):
        choice[:, children] = best[batch[:, None], np.arange(start, stop)[None, :], choice[:, parents]]
    return choice, score
