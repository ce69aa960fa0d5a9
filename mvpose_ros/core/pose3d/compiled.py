"""Compiled (numba) forms of the RPSM's hot path; the numpy forms stay the reference.

A refinement pass is a few hundred small numpy calls on arrays of a few hundred entries, so its cost is
the calls, not the arithmetic. These loops do the same arithmetic in one call each:

- ``peak_log_score``: ``peak_unary.PeakUnary.log_score`` (the robust sum of per-view peak
  log-likelihoods), same formula, float64;
- ``refine_dp``: ``max_product.refine_pass``'s exact tree max-product over per-joint candidates, with the
  hard limb gate and the soft limb term, same edge order (deepest first) and first-maximum tie-breaking;
- ``project_rig``: ``CameraRig.project_planes`` (pinhole, plumb_bob and h36m distortion, the validity
  radius) followed by the heatmap affine, as ``heatmaps.views.HeatmapViews.project`` does it;
- ``refine_passes``: all refinement passes of ``pictorial._refine`` in one call (candidates, projection,
  peak unary, tree DP, choice), for rig cameras and the peak unary; the same arithmetic as the three
  kernels above, frame by frame;
- ``find_peaks``: ``heatmaps.peaks.find_peaks`` (peak after peak with a masked disk, log-parabola fits);
- ``robust_points``: ``robust_start.robust_peaks`` from the heatmap peaks: to ideal image pixels (inverse
  affine, undistortion by the same fixed-point iteration, per point), RANSAC over view pairs, inlier
  re-selection and final normal-equation points (3x3 solves by LU with partial pivoting).

numba's compile time is about proportional to the operations in the source (each array access, loop,
call or branch is typed and lowered in Python, then LLVM works on the IR: a few ms of CPU each), so the
kernels are written for it: the wrappers allocate every output and scratch array with numpy and the
kernels only loop (an allocation inside a kernel compiles numpy's allocation code, ~0.5 s of CPU per
process); few array arguments (each costs ~15 ms in the CPython wrapper: outputs and scratch are packed);
one call site per helper (LLVM inlines each site again); no ``min``/``max`` builtins (each is a compiled
overload) and no literal arguments to a helper (each literal value compiles a new specialization); one
signature per kernel (float64, C-contiguous, the affine always a (B|1|0, V, 6) array). ``AVAILABLE`` is False when
numba is not installed. Compiled with ``cache=True`` (numba's on-disk cache
beside this file, or ``NUMBA_CACHE_DIR``). Kernels are compiled per group (``GROUPS``), lazily: the first
``ready(name, ...)`` asks a background thread for those groups and says whether they are usable; until
then callers use the numpy forms, so no estimate waits for the compiler; each caller asks for its own group,
so the fused passes serve as soon as they are compiled. ``ready()`` without names means
the groups an RPSM estimate through a rig uses (``PRODUCT``); ``refine_dp`` (the per-pass DP of views
without a rig) is compiled only where it is asked for. ``wait()`` blocks until groups are usable
(tests, benchmarks, nodes); ``bench/bench_rpsm.py`` measures the compile per group. ``cached()`` says, from
numba's cache indexes alone, whether a ``wait`` would load rather than compile; ``hold(True)`` keeps ``ready``
from asking while another process fills the cache (``kernel_warmup``: a node's cold start).
"""

from __future__ import annotations

import importlib.util
import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import NamedTuple

import numpy as np

#: numba is installed (it is imported, and the kernels compiled, only in the background thread:
#: importing it costs a second of CPU that a node's start-up should not pay).
AVAILABLE = importlib.util.find_spec("numba") is not None
_KERNELS: list[str] = []  # the functions ``_jit`` marked, made dispatchers in place by ``_make_dispatchers``
_INNER: list[str] = []  # those of them only kernels call

__all__ = ["AVAILABLE", "GROUPS", "PRODUCT", "ready", "wait", "only", "hold", "cached", "cache_counts",
           "peak_log_score", "refine_dp", "project_rig", "refine_passes", "robust_points", "find_peaks",
           "rig_parameters"]


def _c(array: np.ndarray, dtype: type = np.float64) -> np.ndarray:
    """A writable C-contiguous copy when needed: numba compiles once per array layout and writability."""
    array = np.asarray(array, dtype=dtype)
    return array if array.flags.c_contiguous and array.flags.writeable else np.array(array, dtype=dtype, order="C")


def _jit(function):
    """Mark a kernel: ``_make_dispatchers`` replaces it by its numba dispatcher (compiled at its first call)."""
    _KERNELS.append(function.__name__)
    return function


def _jit_inner(function):
    """Mark a helper only kernels call: compiled without a CPython wrapper (less to compile)."""
    _INNER.append(function.__name__)
    return _jit(function)


def _make_dispatchers() -> None:
    """Import numba and replace every marked kernel by its dispatcher (nothing is compiled yet)."""
    import numba

    for name in _KERNELS:
        options = {"no_cpython_wrapper": True} if name in _INNER else {}
        globals()[name] = numba.njit(cache=True, nogil=True, error_model="numpy", **options)(globals()[name])


@_jit
def _peak_log_score(peaks, weight, uv, floor, out):  # pragma: no cover - compiled
    """Writes out (B, J, M). peaks (B, V, J, K, 4): u, v, log relative height, variance with the spread; uv
    (B, V, 1|J, M, 2) heatmap px.
    """
    B, V, J, K = peaks.shape[0], peaks.shape[1], peaks.shape[2], peaks.shape[3]
    shared = uv.shape[2] == 1
    for b in range(B):
        for view in range(V):
            for j in range(J):
                w = weight[b, view, j]
                if w == 0.0:
                    continue
                jj = 0 if shared else j
                for m in range(uv.shape[3]):
                    x, y = uv[b, view, jj, m, 0], uv[b, view, jj, m, 1]
                    best = -floor
                    if x == x and y == y:  # NaN (behind a camera): the floor
                        for k in range(K):
                            r = peaks[b, view, j, k, 2]
                            if r == -np.inf:  # no such peak (skipped: its division costs more than the test)
                                continue
                            dx, dy = x - peaks[b, view, j, k, 0], y - peaks[b, view, j, k, 1]
                            value = r - (dx * dx + dy * dy) * (0.5 / peaks[b, view, j, k, 3])
                            if value > best:
                                best = value
                    out[b, j, m] += w * best


def peak_log_score(pu: np.ndarray, pv: np.ndarray, relative: np.ndarray, var: np.ndarray, weight: np.ndarray,
                   uv: np.ndarray, floor: float) -> np.ndarray:
    """(B, J, M) unary of (B, V, 1|J, M, 2) points; arrays as held by ``PeakUnary`` (var with the spread)."""
    peaks = np.stack([pu, pv, relative, var], axis=-1).astype(np.float64, copy=False)
    out = np.zeros((pu.shape[0], pu.shape[2], uv.shape[3]))  # buffers from numpy: no allocation compiled
    _peak_log_score(peaks, _c(weight), _c(uv), float(floor), out)
    return out


@_jit
def _refine_dp(cand, unary, parents, children, lo2, hi2, length, std, soft, root, choice, score, totals, best, child,
               child_total):  # pragma: no cover - compiled
    B, J, C = unary.shape
    E = parents.shape[0]
    for b in range(B):
        for j in range(J):
            for c in range(C):
                totals[j, c] = unary[b, j, c]
        for e in range(E):  # deepest first: a child's total is final before its edge is used
            p, ch = parents[e], children[e]
            low, high = lo2[e], hi2[e]
            for c in range(C):  # the child's candidates and totals, contiguous for the inner loop
                child[c, 0], child[c, 1], child[c, 2] = cand[b, ch, c, 0], cand[b, ch, c, 1], cand[b, ch, c, 2]
                child_total[c] = totals[ch, c]
            for a in range(C):
                top, arg = -np.inf, 0
                ax, ay, az = cand[b, p, a, 0], cand[b, p, a, 1], cand[b, p, a, 2]
                for c in range(C):
                    dx = ax - child[c, 0]
                    dy = ay - child[c, 1]
                    dz = az - child[c, 2]
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 < low or d2 > high:
                        continue
                    value = child_total[c]
                    if soft:
                        q = (math.sqrt(d2) - length[e]) / std[e]
                        value = -0.5 * (q * q) + value
                    if value > top:
                        top, arg = value, c
                best[e, a] = arg
                totals[p, a] += top
        top, arg = -np.inf, 0
        for a in range(C):
            if totals[root, a] > top:
                top, arg = totals[root, a], a
        score[b] = top
        choice[b, root] = arg
        for e in range(E - 1, -1, -1):  # shallowest first: the parent's choice is known
            choice[b, children[e]] = best[e, choice[b, parents[e]]]


def refine_dp(candidates: np.ndarray, log_unary: np.ndarray, parents: np.ndarray, children: np.ndarray,
              lo2: np.ndarray, hi2: np.ndarray, length: np.ndarray, limb_std: np.ndarray | None,
              root: int) -> tuple[np.ndarray, np.ndarray]:
    """``refine_pass`` on edges already sorted deepest first (its ``_RefineTree``); limb_std in that order."""
    soft = limb_std is not None
    std = np.asarray(limb_std, np.float64) if soft else np.ones(len(parents))
    B, J, C = log_unary.shape
    choice, score = np.zeros((B, J), np.int64), np.empty(B)
    _refine_dp(_c(candidates), _c(log_unary), _c(parents, np.int64), _c(children, np.int64), _c(lo2), _c(hi2),
               _c(length), _c(std), soft, int(root), choice, score, np.empty((J, C)),
               np.zeros((len(parents), C), np.int64), np.empty((C, 3)), np.empty(C))
    return choice, score


_MODELS = {"plumb_bob": 1, "h36m": 2}


class RigArrays(NamedTuple):
    """A rig for the kernels, packed so that a kernel takes two arrays, not seven.

    cams (V, 25) per view: R (9), t (3), fx skew cx fy cy, the 5 distortion coefficients in the model's
    order, the squared validity radius, 1.0 for an undistorted camera, the model (0 none, 1 plumb_bob,
    2 h36m); P (V, 3, 4) the linear projection matrices.
    """

    cams: np.ndarray
    P: np.ndarray


_RIGS: dict[int, tuple[object, RigArrays]] = {}  # id -> (rig, arrays): views are often rebuilt per frame


def rig_parameters(rig) -> RigArrays:
    """The arrays the kernels take, from a ``CameraRig`` (kept for the last few rigs: rigs are immutable)."""
    held = _RIGS.get(id(rig))
    if held is not None and held[0] is rig:
        return held[1]
    arrays = _rig_arrays(rig)
    if len(_RIGS) >= 8:
        _RIGS.pop(next(iter(_RIGS)))
    _RIGS[id(rig)] = (rig, arrays)
    return arrays


def _rig_arrays(rig) -> RigArrays:
    p = rig.stacked_parameters
    model = np.zeros(len(rig))
    for name, (views, _) in p["groups"].items():
        model[views] = _MODELS[name]
    k = np.stack([term[:, 0] for term in p["k"]], axis=-1)
    cams = np.concatenate([p["R"].reshape(-1, 9), p["t"], k, p["dist"], p["valid_radius2"],
                           p["undistorted"].astype(np.float64), model[:, None]], axis=1)
    return RigArrays(np.ascontiguousarray(cams, np.float64), np.ascontiguousarray(rig.projection_matrices, np.float64))


@_jit_inner
def _distort(x, y, view, cams):  # pragma: no cover - compiled
    """Normalized (x, y) through view's distortion (``camera._distort_xy``; unchanged for model 0)."""
    model = cams[view, 24]
    if model == 0.0:
        return x, y
    r2 = x * x + y * y
    c0, c1, c2, c3, c4 = cams[view, 17], cams[view, 18], cams[view, 19], cams[view, 20], cams[view, 21]
    if model == 1.0:  # plumb_bob: k1 k2 p1 p2 k3
        radial = 1 + r2 * (c0 + r2 * (c1 + r2 * c4))
        return (x * radial + 2 * c2 * x * y + c3 * (r2 + 2 * x * x),
                y * radial + c2 * (r2 + 2 * y * y) + 2 * c3 * x * y)
    scale = 1 + r2 * (c0 + r2 * (c1 + r2 * c2)) + c3 * y + c4 * x  # h36m: k1 k2 k3 p1 p2
    return x * scale + c4 * r2, y * scale + c3 * r2


@_jit_inner
def _project_point(X, Y, Z, view, cams, affine, b):  # pragma: no cover - compiled
    """One world point -> heatmap pixels of one view (NaN behind the camera or outside the valid radius).

    Image pixels through frame b's (B, V, 6) image -> heatmap affine (row 0 when B is 1; none when B is 0).
    """
    cx_ = cams[view, 0] * X + cams[view, 1] * Y + cams[view, 2] * Z + cams[view, 9]
    cy_ = cams[view, 3] * X + cams[view, 4] * Y + cams[view, 5] * Z + cams[view, 10]
    cz_ = cams[view, 6] * X + cams[view, 7] * Y + cams[view, 8] * Z + cams[view, 11]
    x, y = cx_ / cz_, cy_ / cz_
    r2 = x * x + y * y
    if not (cz_ > 0 and (r2 <= cams[view, 22] or cams[view, 23] != 0.0)):
        return math.nan, math.nan
    x, y = _distort(x, y, view, cams)
    u, v = cams[view, 12] * x + cams[view, 13] * y + cams[view, 14], cams[view, 15] * y + cams[view, 16]
    if affine.shape[0] == 0:
        return u, v
    f = b if affine.shape[0] > 1 else 0
    return (affine[f, view, 0] * u + affine[f, view, 1] * v + affine[f, view, 2],
            affine[f, view, 3] * u + affine[f, view, 4] * v + affine[f, view, 5])


@_jit
def _project_rig(points, cams, affine, out):  # pragma: no cover - compiled
    for b in range(points.shape[0]):
        for view in range(cams.shape[0]):
            for n in range(points.shape[1]):
                out[b, view, n, 0], out[b, view, n, 1] = _project_point(points[b, n, 0], points[b, n, 1],
                                                                        points[b, n, 2], view, cams, affine, b)


def _affine6(affine: np.ndarray | None) -> np.ndarray:
    """(B, V, 2, 3) affines as the kernels' (B, V, 6); None (identity) as an empty (0, 1, 6)."""
    if affine is None:
        return np.zeros((0, 1, 6))
    affine = np.asarray(affine, np.float64)
    return _c(affine.reshape(affine.shape[0], affine.shape[1], 6))


def project_rig(parameters: RigArrays, points: np.ndarray, affine: np.ndarray | None) -> np.ndarray:
    """(B, N, 3) world points -> (B, V, N, 2) heatmap px through ``rig_parameters`` and (B, V, 2, 3) affines."""
    points = _c(points)
    out = np.empty((points.shape[0], parameters.cams.shape[0], points.shape[1], 2))
    _project_rig(points, parameters.cams, _affine6(affine), out)
    return out


@_jit
def _refine_passes(starts, lattice, spreads, peaks, weight, cams, affine, edges, limbs, keep, root, floor, history,
                   score, cand, totals, best):  # pragma: no cover - compiled
    """Writes history (T, B, J, 3) and score (B,) in place. starts (1|2, B, J, 3): the estimate (and the first
    pass's extra candidates); lattice (T, C0, 3): each pass's offsets; limbs (E, 4): lo2, hi2, length, std.

    cand (3, J, C) coordinate-major (the DP's inner loop reads each plane contiguously), totals (J + 1, C)
    (row J: one parent's values over the child's candidates), best (E + 1, max(C, J)) int (row E: the
    choice): scratch.
    """
    T, B, J = lattice.shape[0], starts.shape[1], starts.shape[2]
    V, K, E, C0 = cams.shape[0], peaks.shape[3], edges.shape[0], lattice.shape[1]
    ninf = -math.inf
    for b in range(B):
        for step in range(T):
            for j in range(J):  # this pass starts where the last one ended
                for a in range(3):
                    history[step, b, j, a] = history[step - 1, b, j, a] if step > 0 else starts[0, b, j, a]
            C = C0
            for j in range(J):  # the candidates: the lattice around the estimate (+ the estimate, the start)
                for a in range(3):
                    for c in range(C0):
                        cand[a, j, c] = history[step, b, j, a] + lattice[step, c, a]
                    if keep:
                        cand[a, j, C0] = history[step, b, j, a]
                    if step == 0 and starts.shape[0] > 1:
                        cand[a, j, C0 + keep] = starts[1, b, j, a]
            C += keep + (1 if step == 0 and starts.shape[0] > 1 else 0)
            for j in range(J):
                for c in range(C):
                    totals[j, c] = 0.0
            for view in range(V):  # the unary (``peak_log_score``): peaks' variances widened by this pass's spread
                spread2 = spreads[step, b, view] * spreads[step, b, view]
                for j in range(J):
                    w = weight[b, view, j]
                    if w == 0.0:
                        continue
                    for c in range(C):
                        x, y = _project_point(cand[0, j, c], cand[1, j, c], cand[2, j, c], view, cams, affine, b)
                        top = -floor
                        if x == x and y == y:  # NaN (behind a camera): the floor
                            for k in range(K):
                                r = peaks[b, view, j, k, 2]
                                if r == ninf:  # no such peak
                                    continue
                                dx, dy = x - peaks[b, view, j, k, 0], y - peaks[b, view, j, k, 1]
                                value = r - (dx * dx + dy * dy) * (0.5 / (peaks[b, view, j, k, 3] + spread2))
                                if value > top:
                                    top = value
                        totals[j, c] += w * top
            for e in range(E):  # the tree DP (``refine_dp``), deepest edge first; std inf: no soft term
                p, ch = edges[e, 0], edges[e, 1]
                low, high, length, std = limbs[e, 0], limbs[e, 1], limbs[e, 2], limbs[e, 3]  # locals: the
                for a in range(C):  # inner loop stores to totals, so LLVM would reload anything read from arrays
                    ax, ay, az = cand[0, p, a], cand[1, p, a], cand[2, p, a]
                    for c in range(C):  # branch-free over the child's candidates, then the first maximum
                        dx, dy, dz = ax - cand[0, ch, c], ay - cand[1, ch, c], az - cand[2, ch, c]
                        d2 = dx * dx + dy * dy + dz * dz
                        q = (math.sqrt(d2) - length) / std
                        totals[J, c] = -0.5 * (q * q) + totals[ch, c] if (d2 >= low and d2 <= high) else ninf
                    top, arg = ninf, 0
                    for c in range(C):
                        if totals[J, c] > top:
                            top, arg = totals[J, c], c
                    best[e, a] = arg
                    totals[p, a] += top
            top, arg = ninf, 0
            for a in range(C):
                if totals[root, a] > top:
                    top, arg = totals[root, a], a
            if top > ninf:  # no candidate set fits every limb: keep the previous estimate
                score[b] = top
                best[E, root] = arg
                for e in range(E - 1, -1, -1):  # shallowest first: the parent's choice is known
                    best[E, edges[e, 1]] = best[e, best[E, edges[e, 0]]]
                for j in range(J):
                    for a in range(3):
                        history[step, b, j, a] = cand[a, j, best[E, j]]


def refine_passes(joints: np.ndarray, start: np.ndarray | None, keep_current: bool, base: np.ndarray,
                  cells: np.ndarray, spreads: np.ndarray, unary, rig: RigArrays, affine: np.ndarray | None,
                  tree, limb_std: np.ndarray | None, root: int, score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All passes: joints (B, J, 3), start (B, J, 3) or None, base (C, 3) lattice for a unit cell, cells (T,),
    spreads (T, B, V) heatmap px, unary a ``PeakUnary``, rig ``rig_parameters``, tree ``max_product._RefineTree``,
    limb_std in the tree's edge order (None: no soft limb term).

    Returns (history (T, B, J, 3), score (B,)).
    """
    joints = np.asarray(joints, np.float64)
    starts = _c(joints[None] if start is None else np.stack([joints, start]))
    std = np.full(len(tree.parents), np.inf) if limb_std is None else limb_std
    edges = np.stack([tree.parents, tree.children], axis=1).astype(np.int64)
    limbs = np.stack([tree.lo2.ravel(), tree.hi2.ravel(), tree.length, std], axis=1).astype(np.float64)
    cells = np.asarray(cells, np.float64)
    lattice = np.asarray(base, np.float64)[None] * cells[:, None, None]  # (T, C0, 3), as base * cell in the loop
    history = np.empty((len(cells),) + joints.shape)
    score = np.array(score, np.float64)  # a float32 t = 0 score must not round the passes' scores
    packed = unary.packed
    J, E = joints.shape[1], len(edges)
    C = len(base) + int(keep_current) + (start is not None)
    _refine_passes(starts, lattice, _c(spreads), packed, _c(unary.weight), rig.cams, _affine6(affine), edges, limbs,
                   int(keep_current), int(root), float(unary.floor), history, score, np.empty((3, J, C)),
                   np.empty((J + 1, C)), np.zeros((E + 1, max(C, J)), np.int64))
    return history, score


@_jit_inner
def _fit(b, j, select, ideal, P, uv, weight, cams, affine, system, X, err):  # pragma: no cover - compiled
    """The normal-equation point of the views with select[view] > 0 into X, and every view's heatmap-px error.

    Rows of the views' unit-norm DLT rows times select (``robust_start._view_normals``), summed in
    system[:4] (4, 4), solved by LU with partial pivoting in system[4:7] (3, 4) (``np.linalg.solve``). NaN
    and False with fewer than 2 selected views or a singular system. err[view]: distance of X's
    projection to the observation (inf: none, or no point).
    """
    V = P.shape[0]
    for i in range(4):
        for m in range(4):
            system[i, m] = 0.0
    count = 0
    for view in range(V):
        w = select[view]
        if not w > 0:
            continue
        count += 1
        u, v = ideal[view, 0], ideal[view, 1]
        if not (u == u and v == v):
            continue
        for which in range(2):  # the view's two DLT rows, unit norm
            x = u if which == 0 else v
            norm = 0.0
            for i in range(4):
                system[7, i] = x * P[view, 2, i] - P[view, which, i]
                norm += system[7, i] * system[7, i]
            norm = math.sqrt(norm) if norm > 1e-24 else 1e-12
            for i in range(4):
                for m in range(4):
                    system[i, m] += w * (system[7, i] / norm) * (system[7, m] / norm)
    ok = count >= 2
    for i in range(3):  # M[:3, :3] x = -M[:3, 3]
        for m in range(3):
            system[4 + i, m] = system[i, m]
        system[4 + i, 3] = -system[i, 3]
    for col in range(3):
        pivot = col
        for r in range(col + 1, 3):
            if abs(system[4 + r, col]) > abs(system[4 + pivot, col]):
                pivot = r
        if system[4 + pivot, col] == 0.0:
            ok = False
            break
        if pivot != col:
            for m in range(4):
                system[4 + col, m], system[4 + pivot, m] = system[4 + pivot, m], system[4 + col, m]
        for r in range(col + 1, 3):
            f = system[4 + r, col] / system[4 + col, col]
            for m in range(col, 4):
                system[4 + r, m] -= f * system[4 + col, m]
    for i in range(2, -1, -1):
        acc = system[4 + i, 3]
        for m in range(i + 1, 3):
            acc -= system[4 + i, m] * X[m]
        X[i] = acc / system[4 + i, i] if ok else math.nan
    for view in range(V):
        err[view] = math.inf
        if weight[b, view, j] > 0 and X[0] == X[0]:
            x, y = _project_point(X[0], X[1], X[2], view, cams, affine, b)
            e = math.hypot(x - uv[b, view, j, 0], y - uv[b, view, j, 1])
            if e == e:
                err[view] = e
    return ok


@_jit
def _robust_points(uv, image, weight, threshold, cams, P, affine, out, ideal, work, system):  # pragma: no cover
    """Writes out (B, J, 3 + 2V): point, inlier flags (1.0 / 0.0), heatmap-px errors (zeros in).

    image (B, V, J, 2): the observations in image px; scratch: ideal (V, 2) one joint's ideal-pinhole
    points, work (4, V) rows err, inliers, again, selection; system (8, 4).
    """
    B, V, J = weight.shape
    for b in range(B):
        for j in range(J):
            for view in range(V):  # ideal-pinhole points: ``camera._undistort``'s fixed-point iteration per point
                ideal[view, 0], ideal[view, 1] = math.nan, math.nan
                if not weight[b, view, j] > 0:
                    continue
                yd = (image[b, view, j, 1] - cams[view, 16]) / cams[view, 15]
                xd = (image[b, view, j, 0] - cams[view, 14] - cams[view, 13] * yd) / cams[view, 12]
                x, y = xd, yd
                if cams[view, 24] != 0.0:
                    for _ in range(30):  # camera._UNDISTORT_ITERATIONS, tolerance 1e-15
                        dx, dy = _distort(x, y, view, cams)
                        step_x, step_y = xd - dx, yd - dy
                        x, y = x + step_x, y + step_y
                        if not (abs(step_x) > 1e-15 or abs(step_y) > 1e-15):
                            break
                ideal[view, 0] = cams[view, 12] * x + cams[view, 13] * y + cams[view, 14]
                ideal[view, 1] = cams[view, 15] * y + cams[view, 16]
            best_cost, pairs, a, c, ok = math.inf, V * (V - 1) // 2, 0, 0, False
            for trial in range(pairs + 2):  # one fit per trial: every view pair, then the inliers twice
                if trial < pairs:  # the pairs in order (0, 1), (0, 2), ..., (1, 2), ...: first minimum as np.argmin
                    c += 1
                    if c == V:
                        a, c = a + 1, a + 2
                    if weight[b, a, j] <= 0 or weight[b, c, j] <= 0:
                        continue
                    for view in range(V):
                        work[3, view] = 1.0 if (view == a or view == c) else 0.0
                else:
                    if best_cost == math.inf:  # no usable pair
                        break
                    if trial == pairs + 1:  # re-selected once: kept if no fewer views agree with the point
                        n_inl, n_again = 0.0, 0.0
                        for view in range(V):
                            work[2, view] = 1.0 if (weight[b, view, j] > 0 and work[0, view] < threshold) else 0.0
                            n_inl += work[1, view]
                            n_again += work[2, view]
                        if n_again >= n_inl:
                            for view in range(V):
                                work[1, view] = work[2, view]
                    for view in range(V):
                        work[3, view] = weight[b, view, j] * work[1, view]
                ok = _fit(b, j, work[3], ideal, P, uv, weight, cams, affine, system, out[b, j], work[0])
                if trial < pairs and ok:  # MSAC cost
                    cost = 0.0
                    for view in range(V):
                        e = work[0, view] if work[0, view] < threshold else threshold
                        cost += e * e
                    if cost < best_cost:
                        best_cost = cost
                        for view in range(V):
                            work[1, view] = 1.0 if work[0, view] < threshold else 0.0
            if best_cost == math.inf:
                for i in range(3):
                    out[b, j, i] = math.nan
                for view in range(V):
                    out[b, j, 3 + V + view] = math.inf
                continue
            for view in range(V):
                out[b, j, 3 + V + view] = work[0, view]
                out[b, j, 3 + view] = 1.0 if (ok and work[1, view] > 0 and work[0, view] < math.inf) else 0.0


def robust_points(uv: np.ndarray, weight: np.ndarray, threshold: float, rig: RigArrays,
                  affine: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """(points (B, J, 3), inliers (B, V, J), errors (B, V, J) heatmap px) as ``robust_start`` computes them.

    uv : (B, V, J, 2) heatmap px of the strongest peaks (finite); weight : (B, V, J), 0 for no observation;
    affine : (B, V, 2, 3) image -> heatmap, None for the identity.
    """
    weight, uv = _c(weight), _c(uv)
    B, V, J = weight.shape
    image = uv if affine is None else _c(_to_image(uv, affine))
    out = np.zeros((B, J, 3 + 2 * V))
    _robust_points(uv, image, weight, float(threshold), rig.cams, rig.P, _affine6(affine), out, np.empty((V, 2)),
                   np.zeros((4, V)), np.empty((8, 4)))
    points = np.ascontiguousarray(out[..., :3])
    return points, np.moveaxis(out[..., 3:3 + V], 2, 1) > 0, np.ascontiguousarray(np.moveaxis(out[..., 3 + V:], 2, 1))


def _to_image(uv: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """(B, V, J, 2) heatmap px -> image px through the inverse of (B, V, 2, 3) image -> heatmap affines."""
    a = np.asarray(affine, np.float64)[:, :, None]  # (B, V, 1, 2, 3)
    det = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    i00, i01, i10, i11 = a[..., 1, 1] / det, -a[..., 0, 1] / det, -a[..., 1, 0] / det, a[..., 0, 0] / det
    t0, t1 = a[..., 0, 2], a[..., 1, 2]
    u, v = uv[..., 0], uv[..., 1]
    return np.stack([i00 * u + i01 * v + -(i00 * t0 + i01 * t1), i10 * u + i11 * v + -(i10 * t0 + i11 * t1)], axis=-1)


@_jit
def _find_peaks(flat, H, W, min_ratio, min_width, out, disks):  # pragma: no cover - compiled
    """Writes out (N, k, 4): u, v, height, width (zeros in); disks (k, 3) row, column, squared radius: scratch."""
    N, k = out.shape[0], out.shape[1]
    min_var, side = min_width * min_width, float(H if H > W else W)
    for i in range(N):
        for n in range(k):
            best, index = -np.inf, 0
            for r in range(H):  # row by row: no integer division per pixel
                base = r * W
                for c in range(W):
                    value = np.float64(flat[i, base + c])
                    if value > best:
                        for m in range(n):  # inside an earlier peak's disk: masked (-1), as numpy's work map
                            dr, dc = r - disks[m, 0], c - disks[m, 1]
                            if dr * dr + dc * dc <= disks[m, 2]:
                                value = -1.0
                                break
                        if value > best:
                            best, index = value, base + c
            row, col = index // W, index % W
            centre = np.float64(flat[i, index])
            left = np.float64(flat[i, index - 1]) if col > 0 else 0.0
            right = np.float64(flat[i, index + 1]) if col < W - 1 else 0.0
            up = np.float64(flat[i, index - W]) if row > 0 else 0.0
            down = np.float64(flat[i, index + W]) if row < H - 1 else 0.0
            du, var_u, gain_u, dv, var_v, gain_v = 0.0, min_var, 0.0, 0.0, min_var, 0.0
            for axis in range(2):  # a Gaussian through the peak and its neighbours in u, then in v (``peaks``)
                low, high = (left, right) if axis == 0 else (up, down)
                offset, var, gain = 0.0, min_var, 0.0  # degenerate samples
                if low > 0 and high > 0 and centre > 0:
                    ll, lc, lr = math.log(low), math.log(centre), math.log(high)
                    curvature = ll - 2.0 * lc + lr
                    if curvature < 0:
                        offset = 0.5 * (ll - lr) / curvature
                        offset = -0.5 if offset < -0.5 else (0.5 if offset > 0.5 else offset)
                        var = -1.0 / curvature
                        var = var if var > min_var else min_var
                        gain = -0.5 * curvature * offset * offset
                if axis == 0:
                    du, var_u, gain_u = offset, var, gain
                else:
                    dv, var_v, gain_v = offset, var, gain
            found = centre > 0 and best > 0
            if n > 0:
                found = (found and centre >= min_ratio * out[i, 0, 2] and centre >= left and centre >= right
                         and centre >= up and centre >= down)
            sigma = math.sqrt(0.5 * (var_u + var_v))
            out[i, n, 3] = sigma
            if found:
                out[i, n, 0], out[i, n, 1] = col + du, row + dv
                out[i, n, 2] = centre * math.exp(gain_u + gain_v)
            radius = 2.0 * sigma if 2.0 * sigma > 2.0 else 2.0
            radius = radius if radius < side else side
            disks[n, 0], disks[n, 1], disks[n, 2] = row, col, radius * radius


def find_peaks(maps: np.ndarray, k: int, min_ratio: float, min_width: float) -> tuple[np.ndarray, ...]:
    """(uv (B, V, J, K, 2), height, width) of (B, V, J, H, W) float32 maps, as ``heatmaps.peaks.find_peaks``."""
    B, V, J, H, W = maps.shape
    flat = _c(maps, np.float32).reshape(B * V * J, H * W)
    out = np.zeros((len(flat), k, 4))
    _find_peaks(flat, H, W, float(min_ratio), float(min_width), out, np.zeros((k, 3)))
    out = out.reshape(B, V, J, k, 4)
    return out[..., :2], out[..., 2], out[..., 3]


def _tiny_rig() -> RigArrays:
    cams = np.zeros((2, 25))
    cams[:, [0, 4, 8]] = 1.0
    cams[:, 11], cams[:, 12], cams[:, 15], cams[:, 22] = 5.0, 500.0, 500.0, 1.0
    cams[1, 24] = 2.0
    P = np.zeros((2, 3, 4))
    P[:, [0, 1, 2], [0, 1, 2]] = 1.0
    return RigArrays(cams, P)


class _TinyUnary:  # the attributes refine_passes reads from a PeakUnary
    packed, weight, floor = np.zeros((1, 2, 1, 1, 4)), np.ones((1, 2, 1)), 4.5


class _TinyTree:  # the attributes refine_passes reads from a max_product._RefineTree
    parents = children = np.zeros(0, np.int64)
    lo2 = hi2 = length = np.zeros(0)


def _warm_project_rig() -> None:
    for affine in (None, np.zeros((1, 2, 2, 3))):
        project_rig(_tiny_rig(), np.zeros((1, 1, 3)), affine)


def _warm_peak_log_score() -> None:
    peaks = [np.zeros((1, 1, 1, 1)) for _ in range(4)]
    peak_log_score(*peaks, np.ones((1, 1, 1)), np.zeros((1, 1, 1, 1, 2)), 4.5)


def _warm_refine_dp() -> None:
    tree = _TinyTree
    for std in (None, np.zeros(0)):
        refine_dp(np.zeros((1, 1, 1, 3)), np.zeros((1, 1, 1)), tree.parents, tree.children, tree.lo2, tree.hi2,
                  tree.length, std, 0)


def _warm_refine_passes() -> None:
    for affine in (None, np.zeros((1, 2, 2, 3))):
        refine_passes(np.zeros((1, 1, 3)), None, False, np.zeros((1, 3)), np.ones(1), np.zeros((1, 1, 2)), _TinyUnary,
                      _tiny_rig(), affine, _TinyTree, None, 0, np.zeros(1))


def _warm_robust_points() -> None:
    for affine in (None, np.tile(np.eye(2, 3), (1, 2, 1, 1))):
        robust_points(np.zeros((1, 2, 1, 2)), np.zeros((1, 2, 1)), 1.0, _tiny_rig(), affine)


def _warm_find_peaks() -> None:
    find_peaks(np.zeros((1, 1, 1, 3, 3), np.float32), 2, 0.3, 0.4)


#: Kernel groups, each compiled (or loaded from the cache) by calling it once with tiny inputs of the types
#: the callers pass (numba compiles once per argument types).
GROUPS = {"find_peaks": _warm_find_peaks, "robust_points": _warm_robust_points,
          "refine_passes": _warm_refine_passes, "project_rig": _warm_project_rig,
          "peak_log_score": _warm_peak_log_score, "refine_dp": _warm_refine_dp}
#: The groups an RPSM estimate through a rig uses, most time saved per compile second first: the fused passes
#: (and the projection they share with ``project_rig``), then peaks, the grid's unary and the robust start. Each
#: caller switches to its kernel as soon as its group is ready.
PRODUCT = ("refine_passes", "project_rig", "find_peaks", "peak_log_score", "robust_points")

_lock = threading.Lock()
_wanted: list[str] = []  # groups asked for, in order; the worker compiles them one after the other
_done = {name: threading.Event() for name in GROUPS}
_failed: set[str] = set()
_usable: set[str] = set()  # compiled and working
_thread: threading.Thread | None = None
_next = 0  # the next of ``_wanted`` to compile
_made = False  # the dispatchers exist
_make_lock = threading.Lock()
_make_failed = False  # importing numba or making a dispatcher failed (no retry: some may be dispatchers already)
_held = False  # ``hold``: another process compiles the groups; ``ready`` asks for nothing meanwhile
_started: float | None = None
#: Seconds each group's compile (or cache load) took in this process, in the order they ran; a group shares
#: callees with the ones before it (``_project_point`` ...), which it then does not compile again.
group_seconds: dict[str, float] = {}
#: The same in CPU seconds of the compiling thread (what a busy host does not inflate).
group_cpu_seconds: dict[str, float] = {}
#: Seconds from the first request until every ``PRODUCT`` group was usable (import of numba included).
warm_seconds: float | None = None
import_seconds: float | None = None
import_cpu_seconds: float | None = None


def _worker() -> None:
    """Import numba (once), then compile the asked-for groups in order until none is left."""
    global _thread, _next, warm_seconds
    if not _ensure_dispatchers():  # a broken numba install: the numpy path stays in use
        _failed.update(GROUPS)
        for event in _done.values():
            event.set()
        return
    while True:
        with _lock:
            if _next == len(_wanted):
                _thread = None  # a later request starts a new worker
                return
            name = _wanted[_next]
            _next += 1
        begin, cpu = time.perf_counter(), time.thread_time()
        try:
            GROUPS[name]()
        except Exception:  # noqa: BLE001 - this group stays on its numpy form
            _failed.add(name)
        group_seconds[name] = time.perf_counter() - begin
        group_cpu_seconds[name] = time.thread_time() - cpu
        if name not in _failed:
            _usable.add(name)
        _done[name].set()
        if warm_seconds is None and all(_done[n].is_set() for n in PRODUCT):
            warm_seconds = time.perf_counter() - _started


def _request(names: tuple[str, ...]) -> None:
    global _thread, _started
    with _lock:
        new = [n for n in names if n not in _wanted]
        if not new:
            return
        unknown = [n for n in new if n not in GROUPS]
        if unknown:
            raise ValueError(f"unknown kernel groups {unknown} (known: {sorted(GROUPS)})")
        _wanted.extend(new)
        if _started is None:
            _started = time.perf_counter()
        if _thread is None:
            _thread = threading.Thread(target=_worker, name="rpsm-numba-warm", daemon=True)
            _thread.start()


def ready(*names: str) -> bool:
    """Whether the kernel groups ``names`` (default ``PRODUCT``) are usable now; asks for them if not yet."""
    if _usable.issuperset(names or PRODUCT):  # the common case, a few times per estimate
        return True
    if not AVAILABLE or _held:
        return False
    _request(names or PRODUCT)  # nothing new where they were asked for already (compiling, or failed)
    return False


@contextmanager
def only(*names: str) -> Iterator[None]:
    """Inside the block only the usable groups among ``names`` are used: the mixed numpy / compiled paths a
    process takes while its other groups still compile (tests and benchmarks; not thread-safe).
    """
    held = set(_usable)
    _usable.intersection_update(names)
    try:
        yield
    finally:
        _usable.update(held)


def wait(timeout: float | None = None, names: tuple[str, ...] = PRODUCT) -> bool:
    """Block until the groups ``names`` are usable (asking for them if needed); False without numba or on timeout."""
    if not AVAILABLE:
        return False
    _request(tuple(names))
    deadline = None if timeout is None else time.monotonic() + timeout
    for name in names:
        left = None if deadline is None else max(0.0, deadline - time.monotonic())
        if not _done[name].wait(left):
            return False
    return not any(n in _failed for n in names)


def _ensure_dispatchers() -> bool:
    """Make the dispatchers once, in whichever thread comes first; False where numba or its cache is unusable."""
    global _made, _make_failed, import_seconds, import_cpu_seconds
    with _make_lock:
        if not _made and not _make_failed:
            begin, cpu = time.perf_counter(), time.thread_time()
            try:
                _make_dispatchers()  # raises RuntimeError where no cache folder is writable (cache=True)
            except Exception:  # noqa: BLE001 - a broken numba install: the numpy path stays in use
                _make_failed = True
                return False
            import_seconds, import_cpu_seconds = time.perf_counter() - begin, time.thread_time() - cpu
            _made = True
    return _made


def hold(held: bool) -> None:
    """While held, ``ready`` is False for groups not yet usable and asks for nothing: another process compiles
    them into the cache (``kernel_warmup``), and this one must not compile them beside it (the GIL).
    """
    global _held
    _held = held


def _kernels_of(names: tuple[str, ...]) -> list[str]:
    """The kernels the groups ``names`` call: every kernel but the entry points of the other groups."""
    other = {"_" + group for group in GROUPS if group not in names}
    return [k for k in _KERNELS if k not in other]


def cached(names: tuple[str, ...] = PRODUCT) -> bool | None:
    """Whether numba's on-disk cache holds every kernel of the groups ``names`` for this source, numba and CPU, so
    that ``wait`` loads them rather than compiles; None where nothing can be cached (numba not importable, no
    writable cache folder). Reads only the cache indexes: numba's own key (signature, CPU, bytecode hash) in the
    index, which numba drops as a whole when the source file's content hash or numba's version differ.
    """
    if not AVAILABLE or not _ensure_dispatchers():
        return None
    from numba.core.registry import cpu_target

    codegen = cpu_target.target_context.codegen()
    for name in _kernels_of(tuple(names)):
        cache = getattr(globals()[name], "_cache", None)
        index_file = getattr(cache, "_cache_file", None)
        if index_file is None:  # caching disabled (a NullCache)
            return None
        try:
            cache._impl.locator.ensure_cache_path()
        except OSError:
            return None
        if not any(key[1:] == cache._index_key(key[0], codegen)[1:] for key in index_file._load_index()):
            return False
    return True


def cache_counts(names: tuple[str, ...] = PRODUCT) -> dict[str, int]:
    """Signatures of the groups' kernels numba loaded from its cache (hits) and compiled (misses) in this process."""
    if not _made:
        return {"hits": 0, "misses": 0}
    stats = [globals()[name].stats for name in _kernels_of(tuple(names))]
    return {"hits": sum(sum(s.cache_hits.values()) for s in stats),
            "misses": sum(sum(s.cache_misses.values()) for s in stats)}
