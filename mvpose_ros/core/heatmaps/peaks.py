"""Each heatmap as a few Gaussian peaks: sub-pixel centre, height and width, found once per map.

The RPSM's unary (``pose3d.peak_unary.PeakUnary``) evaluates these fitted peaks instead of interpolating
the map, so it can be blurred to any scale exactly (a Gaussian widened by a Gaussian) and it does not
depend on the heatmap's resolution: a sharp 256 px map and a broad 64 px map of the same detection give
the same peak in image pixels. Its centre and width come from a parabola through the logs of the peak
and its 4 neighbours (exact for a sampled Gaussian at any sigma, as in DARK-style decoding).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MapPeaks", "find_peaks", "MIN_WIDTH_PX"]

#: Narrowest peak width (heatmap px): a peak whose neighbours are all (flushed) zeros.
MIN_WIDTH_PX = 0.4


@dataclass(frozen=True)
class MapPeaks:
    """Up to K peaks per map of (B, V, J) maps, strongest first.

    uv : (B, V, J, K, 2) heatmap pixels (0 where there is no peak); height : (B, V, J, K) peak values
    (of the fitted Gaussian, not of its nearest sample), 0 where there is no peak; width : (B, V, J, K)
    Gaussian sigma, heatmap pixels (isotropic: the root mean square of the u and v widths).
    """

    uv: np.ndarray
    height: np.ndarray
    width: np.ndarray


def _log_parabola(left: np.ndarray, centre: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, ...]:
    """Offset in [-0.5, 0.5], variance and log gain (vertex over centre) of a Gaussian through three samples.

    Degenerate samples (a zero neighbour, no curvature) give (0, MIN_WIDTH^2, 0).
    """
    ok = (left > 0) & (right > 0) & (centre > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        logs = [np.log(np.where(ok, x, 1.0)) for x in (left, centre, right)]
        curvature = logs[0] - 2.0 * logs[1] + logs[2]
        good = ok & (curvature < 0)
        offset = np.where(good, np.clip(0.5 * (logs[0] - logs[2]) / curvature, -0.5, 0.5), 0.0)
        variance = np.where(good, -1.0 / curvature, MIN_WIDTH_PX ** 2)
        gain = np.where(good, -0.5 * curvature * offset * offset, 0.0)
    return offset, np.maximum(variance, MIN_WIDTH_PX ** 2), gain


def find_peaks(maps: np.ndarray, k: int = 2, min_ratio: float = 0.3, compiled_ok: bool = True) -> MapPeaks:
    """Peaks of (B, V, J, H, W) float32 maps (finite, non-negative; NaN maps zeroed by the caller).

    Peak after peak: the map's argmax, then the argmax once a disk of 2 fitted widths (at least 2 px)
    around every earlier peak is masked; a later peak must be a local maximum (>= its 4 neighbours)
    of at least ``min_ratio`` of the first. ``compiled_ok``: use ``pose3d.compiled.find_peaks`` when ready.
    """
    from mvpose_ros.core.pose3d import compiled  # the numba form, where it is ready (same results)

    if compiled_ok and compiled.ready("find_peaks"):
        return MapPeaks(*compiled.find_peaks(maps, k, min_ratio, MIN_WIDTH_PX))
    B, V, J, H, W = maps.shape
    flat = np.ascontiguousarray(maps, dtype=np.float32).reshape(B * V * J, H * W)
    work = flat.copy() if k > 1 else flat
    uv, height, width = [], [], []
    for n in range(k):
        index = np.argmax(work, axis=-1)
        value = np.take_along_axis(flat, index[:, None], axis=-1)[:, 0].astype(np.float64)
        row, col = np.divmod(index, W)
        taps = []
        for dr, dc in ((0, -1), (0, 1), (-1, 0), (1, 0)):
            r, c = row + dr, col + dc
            inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
            tap = np.take_along_axis(flat, (np.clip(r, 0, H - 1) * W + np.clip(c, 0, W - 1))[:, None], axis=-1)[:, 0]
            taps.append(np.where(inside, tap, 0.0).astype(np.float64))
        du, var_u, gain_u = _log_parabola(taps[0], value, taps[1])
        dv, var_v, gain_v = _log_parabola(taps[2], value, taps[3])
        found = (value > 0) & (np.take_along_axis(work, index[:, None], axis=-1)[:, 0] > 0)
        if n:
            found &= (value >= min_ratio * height[0]) & (value >= np.max(taps, axis=0))
        value = value * np.exp(gain_u + gain_v)  # the Gaussian's own peak, between the samples
        sigma = np.sqrt(0.5 * (var_u + var_v))
        uv.append(np.where(found[:, None], np.stack([col + du, row + dv], axis=-1), 0.0))
        height.append(np.where(found, value, 0.0))
        width.append(sigma)
        if n + 1 < k:  # mask a disk around this peak for the next one (a window of offsets, not the map)
            radius = np.minimum(np.maximum(2.0 * sigma, 2.0), max(H, W))
            reach = int(np.ceil(radius.max()))
            d = np.arange(-reach, reach + 1)
            dr, dc = (a.ravel() for a in np.meshgrid(d, d, indexing="ij"))
            r, c = row[:, None] + dr, col[:, None] + dc  # (N, window)
            hit = (r >= 0) & (r < H) & (c >= 0) & (c < W) & (dr * dr + dc * dc <= (radius * radius)[:, None])
            np.put_along_axis(work, np.where(hit, r * W + c, index[:, None]), np.float32(-1.0), axis=-1)
    shape = (B, V, J, k)
    return MapPeaks(np.stack(uv, axis=1).reshape(shape + (2,)), np.stack(height, axis=1).reshape(shape),
                    np.stack(width, axis=1).reshape(shape))
