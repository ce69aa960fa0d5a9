"""The RPSM's robust unary from fitted heatmap peaks (``heatmaps.peaks``), resolution- and sharpness-free."""

from __future__ import annotations

from functools import cached_property

import numpy as np

from mvpose_ros.core.heatmaps.peaks import MapPeaks
from mvpose_ros.core.pose3d import compiled as compiled_kernels

__all__ = ["PeakUnary"]


class PeakUnary:
    """The RPSM's robust unary from fitted peaks (``heatmaps.peaks``): a sum of per-view log-likelihoods.

    For joint j at a point whose projection into view v is x: l_v = max over the map's peaks k of
    log(h_k / h_1) - |x - c_k|^2 / (2 s_k^2), floored at -``floor``, and the unary is sum_v w_v l_v with
    w_v the view's confidence (its highest peak, at most 1; 0 for an unusable view). s_k^2 = (share *
    width_k)^2 + noise_v^2 + spread^2: the peak's own width (a share of it), the 2D noise measured on this
    frame (cross-view residuals), and the blur of the current pass (``spread``, matched to its cell).
    With all views agreeing the optimum is the confidence-weighted least-squares point; a view that
    disagrees (a swap, a spurious peak, an outlier) costs only its floor, so the others outvote it.

    peaks : ``MapPeaks`` of (B, V, J) maps; usable : (B, V, J) 1/0; noise : (B, V) heatmap px.
    """

    def __init__(self, peaks: MapPeaks, usable: np.ndarray, noise: np.ndarray, floor: float = 4.5,
                 width_share: float = 0.5, compiled: bool = True) -> None:
        self.compiled = compiled  # numba's log_score (``pose3d.compiled``) where importable; False: numpy
        top = peaks.height[..., 0]
        self.weight = (np.asarray(usable, np.float64) * np.clip(top, 0.0, 1.0))  # (B, V, J)
        with np.errstate(divide="ignore"):
            self.relative = np.where(peaks.height > 0, np.log(np.maximum(peaks.height, 1e-30) /
                                                              np.maximum(top[..., None], 1e-30)), -np.inf)
        self.base_var = (width_share * peaks.width) ** 2 + np.asarray(noise, np.float64)[:, :, None, None] ** 2
        self.pu = np.ascontiguousarray(peaks.uv[..., 0], dtype=np.float64)  # (B, V, J, K)
        self.pv = np.ascontiguousarray(peaks.uv[..., 1], dtype=np.float64)
        self.floor = float(floor)
        self.peak_var = peaks.width ** 2 + np.asarray(noise, np.float64)[:, :, None, None] ** 2

    @cached_property
    def packed(self) -> np.ndarray:
        """(B, V, J, K, 4) pu, pv, relative, base_var side by side: one array for ``compiled.refine_passes``."""
        return np.stack([self.pu, self.pv, self.relative, self.base_var], axis=-1)

    def evidence(self, uv: np.ndarray) -> np.ndarray:
        """(B, J) in [0, 1]: the fitted maps' mean value over usable views at (B, V, J, 1, 2) points.

        Each view gives its confidence times its best peak's relative height and Gaussian at the point,
        with the peak's own width (and the frame's noise): a heatmap value, independent of resolution.
        """
        u, v = uv[..., 0][:, :, :, None, :], uv[..., 1][:, :, :, None, :]
        d2 = (u - self.pu[..., None]) ** 2 + (v - self.pv[..., None]) ** 2  # (B, V, J, K, 1)
        value = np.exp(self.relative[..., None] - d2 / (2.0 * self.peak_var[..., None]))
        value = np.nan_to_num(np.max(value, axis=3)[..., 0])  # (B, V, J)
        used = np.maximum(np.count_nonzero(self.weight > 0, axis=1), 1)
        return np.sum(self.weight * value, axis=1) / used

    def subset(self, keep: np.ndarray) -> PeakUnary:
        """This unary for the frames where the (B,) bool ``keep`` is set."""
        return _Slice(self, keep)

    def _ll(self, uv: np.ndarray, spread: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """(B, V, J, K, M) unfloored log-likelihoods per peak, and the peaks' variances (B, V, J, K)."""
        spread = np.broadcast_to(np.asarray(spread, np.float64), self.weight.shape[:2])
        var = self.base_var + spread[:, :, None, None] ** 2  # (B, V, J, K)
        u, v = uv[..., 0][:, :, :, None, :], uv[..., 1][:, :, :, None, :]  # (B, V, 1|J, 1, M)
        d2 = (u - self.pu[..., None]) ** 2 + (v - self.pv[..., None]) ** 2  # (B, V, J, K, M)
        d2 *= (-0.5 / var)[..., None]
        d2 += self.relative[..., None]
        return d2, var

    def view_log_likelihood(self, uv: np.ndarray, spread: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Per-view floored log-likelihoods (B, V, J, M) and the variance of the peak that gave each.

        uv : (B, V, 1, M, 2) points shared by all joints or (B, V, J, M, 2) per joint, heatmap px (NaN
        behind a camera: the floor); spread : (B, V) extra blur, heatmap px.
        """
        ll, var = self._ll(uv, spread)
        ll = np.where(np.isnan(ll), -np.inf, ll)
        k = np.argmax(ll, axis=3)  # (B, V, J, M)
        best = np.take_along_axis(ll, k[:, :, :, None], axis=3)[:, :, :, 0]
        chosen_var = np.take_along_axis(np.broadcast_to(var[..., None], ll.shape), k[:, :, :, None], axis=3)[:, :, :, 0]
        return np.maximum(best, -self.floor), chosen_var

    def log_score(self, uv: np.ndarray, spread: np.ndarray | float = 0.0) -> np.ndarray:
        """(B, J, M) sum over views of the weighted floored log-likelihoods (see the class docstring)."""
        B, M = uv.shape[0], uv.shape[-2]
        J = self.weight.shape[2]
        spread = np.broadcast_to(np.asarray(spread, np.float64), self.weight.shape[:2])
        if self.compiled and compiled_kernels.ready("peak_log_score"):
            var = self.base_var + spread[:, :, None, None] ** 2
            return compiled_kernels.peak_log_score(self.pu, self.pv, self.relative, var, self.weight, uv, self.floor)
        step = max(1, int(4_000_000 // max(1, self.weight.shape[1] * J * self.pu.shape[-1] * M)))
        out = np.empty((B, J, M))
        for start in range(0, B, step):  # bounded memory for the t = 0 grid of a large batch
            part = slice(start, start + step)
            ll, _ = _Slice(self, part)._ll(uv[part], spread[part])
            best = np.max(ll, axis=3)  # NaN (behind a camera) propagates: floored below
            best = np.where(best >= -self.floor, best, -self.floor)
            out[part] = np.einsum("bvjm,bvj->bjm", best, self.weight[part])
        return out


class _Slice(PeakUnary):
    """A ``PeakUnary`` restricted to a slice of its frames (shares the arrays)."""

    def __init__(self, parent: PeakUnary, part: slice | np.ndarray) -> None:  # noqa: D107 - no call to super
        self.weight, self.relative, self.base_var = parent.weight[part], parent.relative[part], parent.base_var[part]
        self.pu, self.pv, self.floor = parent.pu[part], parent.pv[part], parent.floor
        self.peak_var, self.compiled = parent.peak_var[part], parent.compiled
