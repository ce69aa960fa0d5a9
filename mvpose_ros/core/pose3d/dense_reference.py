"""Straightforward dense max-product for the PSM: an explicit M x M pairwise table per limb.

The reference that tests and benchmarks hold ``pictorial_dp.max_product_grid`` against. It builds,
for every edge, the boolean table valid[p, c] = | |x_p - x_c| - L | <= epsilon from the bins' world
coordinates (not from integer offsets), so it shares no shortcut with the fast kernel. Memory is
M^2 per edge (16^3 bins: 16.7 M entries), so it is meant for small grids and timing comparisons.
"""

from __future__ import annotations

import numpy as np

from mvpose_ros.core.pose3d.max_product import grid_offsets
from mvpose_ros.core.skeleton import Skeleton

__all__ = ["limb_table", "max_product_dense", "max_product_dense_grid"]


def limb_table(points: np.ndarray, length: float, epsilon: float) -> np.ndarray:
    """(M, M) bool: bins p, c of ``points`` (M, 3) are ``length`` +- ``epsilon`` apart."""
    dist = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    return np.abs(dist - length) <= epsilon


def max_product_dense(
    log_unary: np.ndarray, points: np.ndarray, skeleton: Skeleton, lengths: np.ndarray, epsilon: float,
    tables: dict[int, np.ndarray] | None = None,
) -> tuple[np.ndarray, float]:
    """Max-product on a tree where every joint takes one of the M bins ``points`` (M, 3).

    log_unary : (J, M); lengths : (E,) in ``skeleton.edges`` order. ``tables`` may pass the
    child -> ``limb_table`` dict to reuse across frames. Returns (bins (J,), best total score); the
    score is -inf where no configuration fits every limb, and the bins then come from the unary alone.
    """
    J, M = log_unary.shape
    if tables is None:
        tables = {c: limb_table(points, float(lengths[e]), epsilon) for e, (_, c) in enumerate(skeleton.edges)}
    totals: dict[int, np.ndarray] = {}
    messages: dict[int, np.ndarray] = {}
    argmax: dict[int, np.ndarray] = {}
    for j in reversed(skeleton.topological_order):
        total = log_unary[j].copy()
        for c in skeleton.children(j):
            total += messages.pop(c)
        totals[j] = total
        if skeleton.parents[j] >= 0:
            scores = np.where(tables[j], total[None, :], -np.inf)  # (M parent, M child)
            argmax[j] = np.argmax(scores, axis=1)
            messages[j] = scores[np.arange(M), argmax[j]]
    bins = np.zeros(J, dtype=np.int64)
    bins[skeleton.root] = int(np.argmax(totals[skeleton.root]))
    if not np.isfinite(totals[skeleton.root][bins[skeleton.root]]):  # no configuration fits: unary alone
        return np.argmax(log_unary, axis=1), -np.inf
    for j in skeleton.topological_order:
        if skeleton.parents[j] >= 0:
            bins[j] = argmax[j][bins[skeleton.parents[j]]]
    return bins, float(totals[skeleton.root][bins[skeleton.root]])


def max_product_dense_grid(
    log_unary: np.ndarray, skeleton: Skeleton, lengths: np.ndarray, epsilon: float, bin_size: float
) -> tuple[np.ndarray, np.ndarray]:
    """``max_product_dense`` with the signature of ``pictorial_dp.max_product_grid`` (frame by frame).

    log_unary : (B, J, N, N, N). Returns (bins (B, J), score (B,)).
    """
    B, J, N = log_unary.shape[:3]
    points = grid_offsets(N, bin_size * (N - 1))
    tables = {c: limb_table(points, float(lengths[e]), epsilon) for e, (_, c) in enumerate(skeleton.edges)}
    bins = np.zeros((B, J), dtype=np.int64)
    score = np.zeros(B, dtype=log_unary.dtype)
    for b in range(B):  # the reference: one frame at a time, as written in the paper
        bins[b], score[b] = max_product_dense(log_unary[b].reshape(J, -1), points, skeleton, lengths, epsilon, tables)
    return bins, score
