"""Views of one set moved to the set's time: each camera's 2D joints shifted along their own track's velocity.

Cameras that are not hardware-synchronized capture a set's views up to half a frame period apart, so
the 3D stage would fuse the person at several moments. ``ViewMotion`` keeps, per camera, the sub-pixel
peak of every joint's heatmap at its previous capture (``heatmaps.maps.argmax_subpixel``); the
velocity from there to this capture, times (set time - capture time), is how far that joint's map is
moved (a bilinear shift of the whole map, so its shape and height stay). A joint is left as it is when
its track is unknown (first set, a gap longer than ``max_gap`` s, no peak now or then) or when the shift
would exceed ``max_shift`` grid pixels (a peak that jumped: a swap, a spurious detection, not motion).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from mvpose_ros.core.heatmaps.maps import argmax_subpixel
from mvpose_ros.errors import MvposeError

__all__ = ["ViewMotion", "shift_maps"]


def shift_maps(maps: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """(J, h, w) maps, each translated by its (du, dv) grid pixels (J, 2), bilinear, zero outside."""
    maps = np.asarray(maps, dtype=np.float32)
    out = maps.copy()
    h, w = maps.shape[-2:]
    for j in np.flatnonzero(np.any(shifts != 0, axis=1)):  # one small warp per moved joint map
        affine = np.array([[1.0, 0.0, shifts[j, 0]], [0.0, 1.0, shifts[j, 1]]])
        out[j] = cv2.warpAffine(maps[j], affine, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                borderValue=0.0)
    return out


class ViewMotion:
    """Per-camera joint tracks on the heatmap grids; ``__call__`` moves a set's views to its time."""

    def __init__(self, max_gap: float = 0.5, max_shift: float = 2.0) -> None:
        if not max_gap > 0 or not max_shift > 0:
            raise MvposeError(f"motion compensation needs max_gap > 0 s and max_shift > 0 px, got {max_gap}, "
                              f"{max_shift}")
        self.max_gap_ns, self.max_shift = round(max_gap * 1e9), float(max_shift)
        self.last: dict[str, tuple[int, np.ndarray]] = {}
        self.shifted = 0  # joint maps moved so far

    def _shifts(self, cam: str, uv: np.ndarray, captured_ns: int, target_ns: int) -> np.ndarray:
        """(J, 2) grid-pixel shifts of one view (0 where the track is unknown or the shift implausible)."""
        previous = self.last.get(cam)
        self.last[cam] = (captured_ns, uv)
        if previous is None or not 0 < captured_ns - previous[0] <= self.max_gap_ns:
            return np.zeros_like(uv)
        velocity = (uv - previous[1]) / ((captured_ns - previous[0]) * 1e-9)
        shifts = velocity * ((target_ns - captured_ns) * 1e-9)
        ok = np.isfinite(shifts).all(axis=1) & (np.linalg.norm(np.nan_to_num(shifts), axis=1) <= self.max_shift)
        return np.where(ok[:, None], shifts, 0.0)

    def __call__(self, cams: Sequence[str], maps: np.ndarray, captured_ns: Sequence[int], target_ns: int) -> np.ndarray:
        """(V, J, h, w) heatmaps of ``cams`` captured at ``captured_ns`` -> the same views at ``target_ns``."""
        maps = np.asarray(maps, dtype=np.float32)
        uv, _ = argmax_subpixel(maps)  # (V, J, 2)
        out = maps.copy()
        for v, (cam, captured) in enumerate(zip(cams, captured_ns)):
            shifts = self._shifts(cam, uv[v], int(captured), int(target_ns))
            if np.any(shifts):
                out[v] = shift_maps(maps[v], shifts)
                self.shifted += int(np.count_nonzero(np.any(shifts != 0, axis=1)))
        return out
