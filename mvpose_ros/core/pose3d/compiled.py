"""Compiled (numba) forms of the RPSM's two per-pass kernels; the numpy forms stay the reference.

A refinement pass is a few hundred small numpy calls on arrays of a few hundred entries, so its cost is
the calls, not the arithmetic. These loops do the same arithmetic in one call each:

- ``peak_log_score``: ``peak_unary.PeakUnary.log_score`` (the robust sum of per-view peak
  log-likelihoods), same formula, float64;
- ``refine_dp``: ``max_product.refine_pass``'s exact tree max-product over per-joint candidates, with the
  hard limb gate and the soft limb term, same edge order (deepest first) and first-maximum tie-breaking;
- ``project_rig``: ``CameraRig.project_planes`` (pinhole, plumb_bob and h36m distortion, the validity
  radius) followed by the heatmap affine, as ``heatmaps.views.HeatmapViews.project`` does it;
- ``refine_passes``: all refinement passes of ``pictorial._refine`` in one call (candidates, the three
  kernels above, the choice), for rig cameras and the peak unary;
- ``find_peaks``: ``heatmaps.peaks.find_peaks`` (peak after peak with a masked disk, log-parabola fits);
- ``robust_points``: ``robust_start.robust_peaks``'s RANSAC over view pairs, inlier re-selection and
  final normal-equation points (3x3 solves by LU with partial pivoting, as ``np.linalg.solve``).

``AVAILABLE`` is False when numba is not installed. Compiled with ``cache=True`` (numba's on-disk cache
beside this file, or ``NUMBA_CACHE_DIR``). ``ready()`` starts compiling (or loading the cache) in a
background thread on its first call and says whether that has finished; until then callers use the
numpy forms, so no estimate waits for the compiler: in a fresh environment compiling takes a few
seconds of one core once (``bench/bench_rpsm.py`` measures it), later processes load the cache in
about 0.3 s. ``wait()`` blocks until the kernels are usable (tests, benchmarks).
"""

from __future__ import annotations

import importlib.util
import threading
import time

import numpy as np

#: numba is installed (it is imported, and the kernels compiled, only in ``ready()``'s background thread:
#: importing it costs a second of CPU that a node's start-up should not pay).
AVAILABLE = importlib.util.find_spec("numba") is not None
_KERNELS: list[str] = []  # the functions ``_jit`` marked, compiled in place by ``_compile_all``

__all__ = ["AVAILABLE", "ready", "wait", "peak_log_score", "refine_dp", "project_rig", "refine_passes",
           "robust_points", "find_peaks"]


def _c(array: np.ndarray, dtype: type = np.float64) -> np.ndarray:
    """A writable C-contiguous copy when needed: numba compiles once per array layout and writability."""
    array = np.asarray(array, dtype=dtype)
    return array if array.flags.c_contiguous and array.flags.writeable else np.array(array, dtype=dtype, order="C")


def _jit(function):
    """Mark a kernel: ``_compile_all`` replaces it by its numba dispatcher (callees first resolved at compile)."""
    _KERNELS.append(function.__name__)
    return function


def _compile_all() -> None:
    """Import numba and replace every marked kernel by its dispatcher (compiled lazily, cached on disk)."""
    import numba

    for name in _KERNELS:
        globals()[name] = numba.njit(cache=True, nogil=True, error_model="numpy")(globals()[name])


@_jit
def _peak_log_score(pu, pv, relative, var, weight, u, v, floor):  # pragma: no cover - compiled
    B, V, J, K = pu.shape
    shared = u.shape[2] == 1
    M = u.shape[3]
    out = np.zeros((B, J, M))
    for b in range(B):
        for view in range(V):
            for j in range(J):
                w = weight[b, view, j]
                if w == 0.0:
                    continue
                jj = 0 if shared else j
                for m in range(M):
                    x, y = u[b, view, jj, m], v[b, view, jj, m]
                    best = -floor
                    if x == x and y == y:  # NaN (behind a camera): the floor
                        for k in range(K):
                            r = relative[b, view, j, k]
                            if r == -np.inf:
                                continue
                            dx, dy = x - pu[b, view, j, k], y - pv[b, view, j, k]
                            value = r - (dx * dx + dy * dy) * (0.5 / var[b, view, j, k])
                            if value > best:
                                best = value
                    out[b, j, m] += w * best
    return out


def peak_log_score(pu: np.ndarray, pv: np.ndarray, relative: np.ndarray, var: np.ndarray, weight: np.ndarray,
                   uv: np.ndarray, floor: float) -> np.ndarray:
    """(B, J, M) unary of (B, V, 1|J, M, 2) points; arrays as held by ``PeakUnary`` (var with the spread)."""
    u = np.ascontiguousarray(uv[..., 0], dtype=np.float64)
    v = np.ascontiguousarray(uv[..., 1], dtype=np.float64)
    return _peak_log_score(_c(pu), _c(pv), _c(relative), _c(var), _c(weight), u, v, float(floor))


@_jit
def _refine_dp(cand, unary, parents, children, lo2, hi2, length, std, soft, root):  # pragma: no cover
    B, J, C = unary.shape
    E = parents.shape[0]
    choice = np.zeros((B, J), np.int64)
    score = np.empty(B)
    totals = np.empty((J, C))
    best = np.zeros((E, C), np.int64)
    child = np.empty((C, 3))
    child_total = np.empty(C)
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
                        q = (np.sqrt(d2) - length[e]) / std[e]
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
    return choice, score


def refine_dp(candidates: np.ndarray, log_unary: np.ndarray, parents: np.ndarray, children: np.ndarray,
              lo2: np.ndarray, hi2: np.ndarray, length: np.ndarray, limb_std: np.ndarray | None,
              root: int) -> tuple[np.ndarray, np.ndarray]:
    """``refine_pass`` on edges already sorted deepest first (its ``_RefineTree``); limb_std in that order."""
    soft = limb_std is not None
    std = np.asarray(limb_std, np.float64) if soft else np.ones(len(parents))
    return _refine_dp(_c(candidates), _c(log_unary), _c(parents, np.int64), _c(children, np.int64), _c(lo2), _c(hi2),
                      _c(length), _c(std), soft, int(root))


_MODELS = {"plumb_bob": 1, "h36m": 2}


@_jit
def _project_point(X, Y, Z, view, R, t, k, model, coeffs, radius2, undistorted):  # pragma: no cover - compiled
    """One world point -> image pixels of one view (NaN behind the camera or outside the valid radius)."""
    cx_ = R[view, 0, 0] * X + R[view, 0, 1] * Y + R[view, 0, 2] * Z + t[view, 0]
    cy_ = R[view, 1, 0] * X + R[view, 1, 1] * Y + R[view, 1, 2] * Z + t[view, 1]
    cz_ = R[view, 2, 0] * X + R[view, 2, 1] * Y + R[view, 2, 2] * Z + t[view, 2]
    x, y = cx_ / cz_, cy_ / cz_
    r2 = x * x + y * y
    if not (cz_ > 0 and (r2 <= radius2[view] or undistorted[view])):
        return np.nan, np.nan
    c0, c1, c2, c3, c4 = coeffs[view, 0], coeffs[view, 1], coeffs[view, 2], coeffs[view, 3], coeffs[view, 4]
    if model[view] == 1:  # plumb_bob: k1 k2 p1 p2 k3
        radial = 1 + r2 * (c0 + r2 * (c1 + r2 * c4))
        xd = x * radial + 2 * c2 * x * y + c3 * (r2 + 2 * x * x)
        yd = y * radial + c2 * (r2 + 2 * y * y) + 2 * c3 * x * y
        x, y = xd, yd
    elif model[view] == 2:  # h36m: k1 k2 k3 p1 p2
        scale = 1 + r2 * (c0 + r2 * (c1 + r2 * c2)) + c3 * y + c4 * x
        x, y = x * scale + c4 * r2, y * scale + c3 * r2
    return k[view, 0] * x + k[view, 1] * y + k[view, 2], k[view, 3] * y + k[view, 4]


@_jit
def _project_rig(points, R, t, k, model, coeffs, radius2, undistorted, affine, identity):  # pragma: no cover
    B, N = points.shape[0], points.shape[1]
    V = R.shape[0]
    u_out = np.empty((B, V, N))
    v_out = np.empty((B, V, N))
    for b in range(B):
        for view in range(V):
            for n in range(N):
                u, v = _project_point(points[b, n, 0], points[b, n, 1], points[b, n, 2], view, R, t, k, model, coeffs,
                                      radius2, undistorted)
                if not identity:
                    a00, a01, a02 = affine[b, view, 0, 0], affine[b, view, 0, 1], affine[b, view, 0, 2]
                    a10, a11, a12 = affine[b, view, 1, 0], affine[b, view, 1, 1], affine[b, view, 1, 2]
                    u, v = a00 * u + a01 * v + a02, a10 * u + a11 * v + a12
                u_out[b, view, n] = u
                v_out[b, view, n] = v
    return u_out, v_out


def rig_parameters(rig) -> tuple[np.ndarray, ...]:
    """The arrays ``project_rig`` takes, from a ``CameraRig`` (compute once per rig)."""
    p = rig.stacked_parameters
    grouped = np.zeros(len(rig), np.int64)
    for name, (views, _) in p["groups"].items():
        grouped[views] = _MODELS[name]
    k = np.stack([term[:, 0] for term in p["k"]], axis=-1)
    return (np.ascontiguousarray(p["R"], np.float64), np.ascontiguousarray(p["t"], np.float64), k, grouped,
            np.ascontiguousarray(p["dist"], np.float64), p["valid_radius2"][:, 0].astype(np.float64),
            p["undistorted"][:, 0].copy())


def project_rig(parameters: tuple[np.ndarray, ...], points: np.ndarray, affine: np.ndarray | None) -> np.ndarray:
    """(B, N, 3) world points -> (B, V, N, 2) heatmap px through ``rig_parameters`` and (B, V, 2, 3) affines."""
    identity = affine is None
    affine = np.zeros((1, 1, 2, 3)) if identity else _c(affine)
    u, v = _project_rig(_c(points), *parameters, affine, identity)
    return np.stack([u, v], axis=-1)


@_jit
def _refine_passes(joints, start, has_start, keep_current, base, cells, spreads, pu, pv, relative, base_var, weight,
                   floor, R, t, k, model, coeffs, radius2, undistorted, affine, identity, parents, children, lo2, hi2,
                   length, std, soft, root, score0):  # pragma: no cover - compiled
    T = cells.shape[0]
    B, J = joints.shape[0], joints.shape[1]
    V, K = pu.shape[1], pu.shape[3]
    history = np.empty((T, B, J, 3))
    score = score0.copy()
    current = joints.copy()
    var = np.empty((B, V, J, K))
    for step in range(T):
        extra_start = step == 0 and has_start
        C = base.shape[0] + (1 if keep_current else 0) + (1 if extra_start else 0)
        cand = np.empty((B, J, C, 3))
        for b in range(B):
            for j in range(J):
                for c in range(base.shape[0]):
                    for a in range(3):
                        cand[b, j, c, a] = current[b, j, a] + base[c, a] * cells[step]
                c = base.shape[0]
                if keep_current:
                    for a in range(3):
                        cand[b, j, c, a] = current[b, j, a]
                    c += 1
                if extra_start:
                    for a in range(3):
                        cand[b, j, c, a] = start[b, j, a]
        u = np.empty((B, V, J, C))
        v = np.empty((B, V, J, C))
        for b in range(B):
            for view in range(V):
                for j in range(J):
                    for c in range(C):
                        x, y = _project_point(cand[b, j, c, 0], cand[b, j, c, 1], cand[b, j, c, 2], view, R, t, k,
                                              model, coeffs, radius2, undistorted)
                        if not identity:
                            a00, a01, a02 = affine[b, view, 0, 0], affine[b, view, 0, 1], affine[b, view, 0, 2]
                            a10, a11, a12 = affine[b, view, 1, 0], affine[b, view, 1, 1], affine[b, view, 1, 2]
                            x, y = a00 * x + a01 * y + a02, a10 * x + a11 * y + a12
                        u[b, view, j, c] = x
                        v[b, view, j, c] = y
        for b in range(B):
            for view in range(V):
                spread2 = spreads[step, b, view] * spreads[step, b, view]
                for j in range(J):
                    for kk in range(K):
                        var[b, view, j, kk] = base_var[b, view, j, kk] + spread2
        unary = _peak_log_score(pu, pv, relative, var, weight, u, v, floor)
        choice, pass_score = _refine_dp(cand, unary, parents, children, lo2, hi2, length, std, soft, root)
        for b in range(B):
            if np.isfinite(pass_score[b]):  # no candidate set fits every limb: keep the previous estimate
                score[b] = pass_score[b]
                for j in range(J):
                    for a in range(3):
                        current[b, j, a] = cand[b, j, choice[b, j], a]
        for b in range(B):  # explicit loops: a slice assignment pulls numba's string-formatting errors in
            for j in range(J):
                for a in range(3):
                    history[step, b, j, a] = current[b, j, a]
    return history, score


def refine_passes(joints: np.ndarray, start: np.ndarray | None, keep_current: bool, base: np.ndarray,
                  cells: np.ndarray, spreads: np.ndarray, unary, rig: tuple[np.ndarray, ...], affine: np.ndarray | None,
                  tree, limb_std: np.ndarray | None, root: int, score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All passes: joints (B, J, 3), start (B, J, 3) or None, base (C, 3) lattice for a unit cell, cells (T,),
    spreads (T, B, V) heatmap px, unary a ``PeakUnary``, rig ``rig_parameters``, tree ``max_product._RefineTree``.

    Returns (history (T, B, J, 3), score (B,)).
    """
    identity = affine is None
    affine = np.zeros((1, 1, 2, 3)) if identity else _c(affine)
    soft = limb_std is not None
    std = np.asarray(limb_std, np.float64) if soft else np.ones(len(tree.parents))
    has_start = start is not None
    start = start if has_start else joints
    return _refine_passes(_c(joints), _c(start), has_start, keep_current, _c(base), _c(cells), _c(spreads),
                          _c(unary.pu), _c(unary.pv), _c(unary.relative), _c(unary.base_var), _c(unary.weight),
                          float(unary.floor), *rig, affine, identity, _c(tree.parents, np.int64),
                          _c(tree.children, np.int64), _c(tree.lo2.ravel()), _c(tree.hi2.ravel()), _c(tree.length),
                          _c(std), soft, int(root), _c(score))


@_jit
def _normal_add(M, ideal, P, b, view, j, w):  # pragma: no cover - compiled
    """M (4, 4) += w A^T A of view's two unit-norm DLT rows for joint j (nothing where the point is NaN)."""
    u, v = ideal[b, view, j, 0], ideal[b, view, j, 1]
    if not (u == u and v == v):
        return
    for which in range(2):
        x = u if which == 0 else v
        row = np.empty(4)
        norm = 0.0
        for i in range(4):
            row[i] = x * P[b, view, 2, i] - P[b, view, which, i]
            norm += row[i] * row[i]
        norm = max(np.sqrt(norm), 1e-12)
        for i in range(4):
            for m in range(4):
                M[i, m] += w * (row[i] / norm) * (row[m] / norm)


@_jit
def _solve3(M, out):  # pragma: no cover - compiled
    """Solve M[:3, :3] x = -M[:3, 3] into ``out`` (LU, partial pivoting); False if singular."""
    A = np.empty((3, 4))
    for i in range(3):
        for m in range(3):
            A[i, m] = M[i, m]
        A[i, 3] = -M[i, 3]
    for col in range(3):
        pivot = col
        for r in range(col + 1, 3):
            if abs(A[r, col]) > abs(A[pivot, col]):
                pivot = r
        if A[pivot, col] == 0.0:
            return False
        if pivot != col:
            for m in range(4):
                A[col, m], A[pivot, m] = A[pivot, m], A[col, m]
        for r in range(col + 1, 3):
            f = A[r, col] / A[col, col]
            for m in range(col, 4):
                A[r, m] -= f * A[col, m]
    for i in range(2, -1, -1):
        acc = A[i, 3]
        for m in range(i + 1, 3):
            acc -= A[i, m] * out[m]
        out[i] = acc / A[i, i]
    return True


@_jit
def _view_errors(X, b, j, uv, weight, R, t, k, model, coeffs, radius2, undistorted, affine, identity, err):
    """err[view] = heatmap-px distance of X's projection to the observation (inf: none)."""  # pragma: no cover
    for view in range(uv.shape[1]):
        err[view] = np.inf
        if weight[b, view, j] <= 0 or not (X[0] == X[0]):
            continue
        x, y = _project_point(X[0], X[1], X[2], view, R, t, k, model, coeffs, radius2, undistorted)
        if not identity:
            a00, a01, a02 = affine[b, view, 0, 0], affine[b, view, 0, 1], affine[b, view, 0, 2]
            a10, a11, a12 = affine[b, view, 1, 0], affine[b, view, 1, 1], affine[b, view, 1, 2]
            x, y = a00 * x + a01 * y + a02, a10 * x + a11 * y + a12
        e = np.hypot(x - uv[b, view, j, 0], y - uv[b, view, j, 1])
        if e == e:
            err[view] = e


@_jit
def _weighted_point(ideal, P, weight, inl, b, j, out):  # pragma: no cover - compiled
    """Write the normal-equation point of the views with weight * inlier > 0 into ``out``; False if < 2 or singular."""
    M = np.zeros((4, 4))
    count = 0
    for view in range(P.shape[1]):
        w = weight[b, view, j] * (1.0 if inl[view] else 0.0)
        if w > 0:
            _normal_add(M, ideal, P, b, view, j, w)
            count += 1
    if count < 2 or not _solve3(M, out):
        out[:] = np.nan
        return False
    return True


@_jit
def _robust_points(ideal, P, weight, uv, threshold, R, t, k, model, coeffs, radius2, undistorted, affine,
                   identity):  # pragma: no cover - compiled
    B, V, J = weight.shape
    points = np.full((B, J, 3), np.nan)
    inliers = np.zeros((B, V, J), np.bool_)
    errors = np.full((B, V, J), np.inf)
    X = np.empty(3)
    err = np.empty(V)
    inl = np.zeros(V, np.bool_)
    again = np.zeros(V, np.bool_)
    for b in range(B):
        for j in range(J):
            best_cost, found = np.inf, False
            for a in range(V):
                for c in range(a + 1, V):
                    if weight[b, a, j] <= 0 or weight[b, c, j] <= 0:
                        continue
                    M = np.zeros((4, 4))
                    _normal_add(M, ideal, P, b, a, j, 1.0)
                    _normal_add(M, ideal, P, b, c, j, 1.0)
                    if not _solve3(M, X):
                        continue
                    _view_errors(X, b, j, uv, weight, R, t, k, model, coeffs, radius2, undistorted, affine, identity,
                                 err)
                    cost = 0.0
                    for view in range(V):
                        e = min(err[view], threshold)
                        cost += e * e
                    if cost < best_cost:  # first minimum, as np.argmin
                        best_cost, found = cost, True
                        for view in range(V):
                            inl[view] = err[view] < threshold
            if not found:
                continue
            _weighted_point(ideal, P, weight, inl, b, j, X)
            _view_errors(X, b, j, uv, weight, R, t, k, model, coeffs, radius2, undistorted, affine, identity, err)
            n_inl, n_again = 0, 0
            for view in range(V):
                again[view] = weight[b, view, j] > 0 and err[view] < threshold
                n_inl += inl[view]
                n_again += again[view]
            if n_again >= n_inl:
                for view in range(V):
                    inl[view] = again[view]
            ok = _weighted_point(ideal, P, weight, inl, b, j, X)
            _view_errors(X, b, j, uv, weight, R, t, k, model, coeffs, radius2, undistorted, affine, identity, err)
            for view in range(V):
                errors[b, view, j] = err[view]
                inliers[b, view, j] = ok and inl[view] and err[view] < np.inf
            if ok:
                for a in range(3):
                    points[b, j, a] = X[a]
    return points, inliers, errors


def robust_points(ideal: np.ndarray, P: np.ndarray, weight: np.ndarray, uv: np.ndarray, threshold: float,
                  rig: tuple[np.ndarray, ...], affine: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """(points (B, J, 3), inliers (B, V, J), errors (B, V, J) heatmap px) as ``robust_start`` computes them."""
    identity = affine is None
    affine = np.zeros((1, 1, 2, 3)) if identity else _c(affine)
    return _robust_points(_c(ideal), _c(P), _c(weight), _c(uv), float(threshold), *rig, affine, identity)


@_jit
def _log_parabola(left, centre, right, min_var):  # pragma: no cover - compiled
    """Offset, variance and log gain of a Gaussian through three samples (``heatmaps.peaks``)."""
    if not (left > 0 and right > 0 and centre > 0):
        return 0.0, min_var, 0.0
    ll, lc, lr = np.log(left), np.log(centre), np.log(right)
    curvature = ll - 2.0 * lc + lr
    if not curvature < 0:
        return 0.0, min_var, 0.0
    offset = min(max(0.5 * (ll - lr) / curvature, -0.5), 0.5)
    return offset, max(-1.0 / curvature, min_var), -0.5 * curvature * offset * offset


@_jit
def _find_peaks(flat, H, W, k, min_ratio, min_width):  # pragma: no cover - compiled
    N = flat.shape[0]
    uv = np.zeros((N, k, 2))
    height = np.zeros((N, k))
    width = np.zeros((N, k))
    prow = np.zeros(k, np.int64)
    pcol = np.zeros(k, np.int64)
    prad2 = np.zeros(k)
    min_var = min_width * min_width
    for i in range(N):
        for n in range(k):
            best, index = -np.inf, 0
            for r in range(H):  # row by row: no integer division per pixel
                base = r * W
                for c in range(W):
                    value = np.float64(flat[i, base + c])
                    if value > best:
                        for m in range(n):  # inside an earlier peak's disk: masked (-1), as numpy's work map
                            dr, dc = r - prow[m], c - pcol[m]
                            if dr * dr + dc * dc <= prad2[m]:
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
            du, var_u, gain_u = _log_parabola(left, centre, right, min_var)
            dv, var_v, gain_v = _log_parabola(up, centre, down, min_var)
            found = centre > 0 and best > 0
            if n > 0:
                found = found and centre >= min_ratio * height[i, 0] and centre >= max(max(left, right), max(up, down))
            sigma = np.sqrt(0.5 * (var_u + var_v))
            width[i, n] = sigma
            if found:
                uv[i, n, 0], uv[i, n, 1] = col + du, row + dv
                height[i, n] = centre * np.exp(gain_u + gain_v)
            radius = min(max(2.0 * sigma, 2.0), max(H, W))
            prow[n], pcol[n], prad2[n] = row, col, radius * radius
    return uv, height, width


def find_peaks(maps: np.ndarray, k: int, min_ratio: float, min_width: float) -> tuple[np.ndarray, ...]:
    """(uv (B, V, J, K, 2), height, width) of (B, V, J, H, W) float32 maps, as ``heatmaps.peaks.find_peaks``."""
    B, V, J, H, W = maps.shape
    flat = _c(maps, np.float32).reshape(B * V * J, H * W)
    uv, height, width = _find_peaks(flat, H, W, int(k), float(min_ratio), float(min_width))
    return uv.reshape(B, V, J, k, 2), height.reshape(B, V, J, k), width.reshape(B, V, J, k)


_warmed = threading.Event()
_start_lock = threading.Lock()
_thread: threading.Thread | None = None
_failed = False
#: Seconds the background compile (or cache load) took, once finished.
warm_seconds: float | None = None


def _warm() -> None:
    """Compile (or load from the cache) every kernel with tiny inputs of the types the callers pass."""
    global warm_seconds, _failed
    start = time.perf_counter()
    try:
        _compile_all()
        f8, i8 = np.float64, np.int64
        rig = (np.eye(3)[None], np.array([[0.0, 0.0, 5.0]]), np.array([[500.0, 0.0, 10.0, 500.0, 10.0]]),
               np.zeros(1, i8), np.zeros((1, 5)), np.ones(1), np.ones(1, bool))
        points = np.zeros((1, 1, 3))
        project_rig(rig, points, None)
        project_rig(rig, points, np.zeros((1, 1, 2, 3)))
        peaks = [np.zeros((1, 1, 1, 1)) for _ in range(4)]
        peak_log_score(*peaks, np.ones((1, 1, 1)), np.zeros((1, 1, 1, 1, 2)), 4.5)
        tree = (np.zeros(0, i8), np.zeros(0, i8), np.zeros(0), np.zeros(0), np.zeros(0))
        refine_dp(np.zeros((1, 1, 1, 3)), np.zeros((1, 1, 1)), *tree, None, 0)
        refine_dp(np.zeros((1, 1, 1, 3)), np.zeros((1, 1, 1)), *tree, np.zeros(0), 0)

        class _Unary:  # the attributes refine_passes reads from a PeakUnary
            pu, pv, relative, base_var = peaks
            weight, floor = np.ones((1, 1, 1)), 4.5

        class _Tree:
            parents, children, lo2, hi2, length = tree

        find_peaks(np.zeros((1, 1, 1, 3, 3), np.float32), 2, 0.3, 0.4)
        robust_points(np.zeros((1, 2, 1, 2)), np.zeros((1, 2, 3, 4)), np.zeros((1, 2, 1)), np.zeros((1, 2, 1, 2)),
                      1.0, rig, None)
        for std in (None, np.zeros(0)):
            for affine in (None, np.zeros((1, 1, 2, 3))):
                refine_passes(points, None, False, np.zeros((1, 3)), np.ones(1, f8), np.zeros((1, 1, 1)), _Unary,
                              rig, affine, _Tree, std, 0, np.zeros(1))
    except Exception:  # noqa: BLE001 - a broken numba install: the numpy path stays in use
        _failed = True
    finally:
        warm_seconds = time.perf_counter() - start
        _warmed.set()


def ready() -> bool:
    """Whether the compiled kernels can be used now (the first call starts preparing them)."""
    global _thread
    if not AVAILABLE:
        return False
    if _thread is None:
        with _start_lock:
            if _thread is None:
                _thread = threading.Thread(target=_warm, name="rpsm-numba-warm", daemon=True)
                _thread.start()
    return _warmed.is_set() and not _failed


def wait(timeout: float | None = None) -> bool:
    """Block until the kernels are usable (starting them if needed); False without numba or on timeout."""
    if not AVAILABLE:
        return False
    ready()
    return _warmed.wait(timeout) and not _failed
