"""Shared scene for the RPSM benchmarks: real mocap through real H36M cameras into 64x64 crop heatmaps.

Heatmaps are rendered per view and frame in a square crop around the person (side 1.25 x the larger
side of the projected ground-truth bounding box, a stand-in for a detector box), 64 x 64, Gaussian
sigma 2 heatmap pixels (about 16 image pixels on H36M), amplitude 1. ``corrupt`` adds, seeded:
pixel jitter of the 2D peaks, an occluded joint (map zeroed) in one view, a left/right swap of the
limbs in one view, and a spurious second peak (stronger than the true one) for one joint in one view.
"""

from __future__ import annotations

import os
import platform
import sys
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib.metadata import version
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
RESULTS = ROOT / "bench" / "results"
H36M_JSON = SHARED / "data" / "cameras" / "h36m_cameras.json"
BONES_JSON = SHARED / "data" / "cameras" / "h36m_bone_lengths.json"
MOCAP = SHARED / "data" / "mocap"
SIZE, SIGMA, MARGIN = 64, 2.0, 1.25
#: H36M17 left/right joint pairs (hips, knees, ankles, shoulders, elbows, wrists).
LEFT_RIGHT = ((1, 4), (2, 5), (3, 6), (11, 14), (12, 15), (13, 16))


def machine() -> dict:
    """Where and with what a benchmark ran (the load average matters: the machine is shared)."""
    return {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": platform.node(),
        "cpu_count": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "python": sys.version.split()[0],
        "numpy": version("numpy"),
        "torch": version("torch"),
    }


def require_shared() -> None:
    if not H36M_JSON.is_file() or not MOCAP.is_dir():
        raise SystemExit(f"this benchmark needs the shared data folder {SHARED} (cameras and mocap)")


def load_rig(subject: str = "S11"):
    from mvpose_ros.core.calibration import load_rig as load

    return load(H36M_JSON, subject=subject)


def load_clips(rig, per_clip: int) -> dict[str, np.ndarray]:
    """Up to ``per_clip`` evenly spaced frames (metres) of every clip, keeping frames that every view sees whole."""
    clips = {}
    for path in sorted(MOCAP.glob("*.npz")):
        joints = np.load(path, allow_pickle=False)["joints_3d_mm"] / 1000.0
        uv = rig.project(joints)
        whole = np.all([cam.in_image(uv[v]).all(axis=-1) for v, cam in enumerate(rig)], axis=0)
        joints = joints[whole]
        if len(joints):
            clips[path.stem] = joints[np.unique(np.linspace(0, len(joints) - 1, per_clip).astype(int))]
    return clips


@dataclass(frozen=True)
class Views:
    """Per-frame 2D truth: image pixels (F, V, J, 2) and image -> heatmap crops (F, V, 2, 3) of 64 px.

    centre (F, V, 2), side (F, V): the crop squares in image pixels, for crops of other sizes (``at``).
    """

    uv: np.ndarray
    to_heatmap: np.ndarray
    centre: np.ndarray | None = None
    side: np.ndarray | None = None

    def at(self, size: int) -> np.ndarray:
        """(F, V, 2, 3) image -> heatmap affines of the same crops for ``size`` x ``size`` heatmaps."""
        from mvpose_ros.core.heatmaps.maps import crop_affine

        return crop_affine(self.centre, self.side, (size, size))


def crops(rig, poses: np.ndarray, seed: int = 0) -> Views:
    """Crops around the projected person, with a few percent of random shift and scale (a detector)."""
    from mvpose_ros.core.heatmaps.maps import crop_affine

    rng = np.random.default_rng(seed)
    uv = np.moveaxis(rig.project(poses), 0, 1)
    lo, hi = uv.min(axis=2), uv.max(axis=2)
    side = MARGIN * np.max(hi - lo, axis=-1) * rng.uniform(0.95, 1.05, size=lo.shape[:2])
    centre = (lo + hi) / 2 + rng.normal(scale=0.03, size=lo.shape) * side[..., None]
    return Views(uv, crop_affine(centre, side, (SIZE, SIZE)), centre, side)


@dataclass(frozen=True)
class Detections:
    """What a strong 2D detector reports per frame and view (image pixels), and what was done to it.

    uv (F, V, J, 2) NaN where the view is missing; confidence (F, V, J) in [0.5, 1], independent of the
    error (the detector does not know its own outliers); outlier (F, V, J), swapped (F, V), missing (F, V).
    """

    uv: np.ndarray
    confidence: np.ndarray
    outlier: np.ndarray
    swapped: np.ndarray
    missing: np.ndarray


def detections(truth: np.ndarray, seed: int, noise_px: tuple[float, float] = (3.0, 5.0), outlier_rate: float = 0.05,
               outlier_px: tuple[float, float] = (20.0, 80.0), swap_rate: float = 0.05,
               missing_rate: float = 0.02) -> Detections:
    """Detector-like 2D noise on (F, V, J, 2) true image pixels (H36M images are 1000 px wide).

    Gaussian noise with a per frame-and-view std drawn from ``noise_px``; a fraction ``outlier_rate`` of the
    joints moved by ``outlier_px`` in a random direction; in a fraction ``swap_rate`` of the frames one view
    has its left and right limbs swapped; in ``missing_rate`` of the frames one view is missing (NaN).
    """
    rng = np.random.default_rng(seed)
    F, V, J = truth.shape[:3]
    std = rng.uniform(*noise_px, size=(F, V, 1, 1))
    uv = truth + rng.normal(size=truth.shape) * std
    outlier = rng.random((F, V, J)) < outlier_rate
    angle = rng.uniform(0, 2 * np.pi, size=(F, V, J))
    radius = rng.uniform(*outlier_px, size=(F, V, J))
    uv += (outlier * radius)[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    swapped = np.zeros((F, V), bool)
    frames = np.flatnonzero(rng.random(F) < swap_rate)
    swapped[frames, rng.integers(0, V, len(frames))] = True
    for left, right in LEFT_RIGHT:
        uv[swapped, left], uv[swapped, right] = uv[swapped, right].copy(), uv[swapped, left].copy()
    missing = np.zeros((F, V), bool)
    frames = np.flatnonzero(rng.random(F) < missing_rate)
    missing[frames, rng.integers(0, V, len(frames))] = True
    uv[missing] = np.nan
    confidence = np.where(missing[..., None], 0.0, rng.uniform(0.5, 1.0, size=(F, V, J)))
    return Detections(uv, confidence, outlier, swapped, missing)


def render_detections(det: Detections, to_heatmap: np.ndarray, size: int, sigma: float) -> np.ndarray:
    """(F, V, J, size, size) float32 Gaussian heatmaps of the detections (amplitude = confidence).

    A missing view gets NaN maps.
    """
    from mvpose_ros.core.heatmaps.maps import apply_affine, render_gaussians

    maps = render_gaussians(apply_affine(to_heatmap, det.uv), size, size, sigma, det.confidence)
    maps[det.missing] = np.nan
    return maps


def render(views: Views, jitter_px: float = 0.0, corrupt: bool = False, seed: int = 0) -> np.ndarray:
    """(F, V, J, 64, 64) heatmaps of the views, optionally jittered (image px std) and corrupted."""
    from mvpose_ros.core.heatmaps.maps import apply_affine, render_gaussians

    rng = np.random.default_rng(seed)
    uv = views.uv + rng.normal(scale=jitter_px, size=views.uv.shape) if jitter_px else views.uv
    heat_uv = apply_affine(views.to_heatmap, uv)
    F, V, J = heat_uv.shape[:3]
    frames = np.arange(F)
    if corrupt:  # a left/right swap of the limbs in one view, in 20 % of the frames
        swap = frames[rng.random(F) < 0.2]
        view = rng.integers(0, V, size=len(swap))
        for left, right in LEFT_RIGHT:
            heat_uv[swap, view, left], heat_uv[swap, view, right] = (heat_uv[swap, view, right].copy(),
                                                                     heat_uv[swap, view, left].copy())
    maps = render_gaussians(heat_uv, SIZE, SIZE, SIGMA)
    if corrupt:
        # An occluded joint: its map zeroed in one view, every frame.
        maps[frames, rng.integers(0, V, F), rng.integers(0, J, F)] = 0.0
        # A spurious peak, 1.2 x the true one, somewhere in the crop, for one joint in one view, 30 % of frames.
        hit = frames[rng.random(F) < 0.3]
        view, joint = rng.integers(0, V, len(hit)), rng.integers(0, J, len(hit))
        spot = rng.uniform(8, SIZE - 8, size=(len(hit), 1, 2))
        spurious = 1.2 * render_gaussians(spot, SIZE, SIZE, SIGMA)[:, 0]
        maps[hit, view, joint] = np.maximum(maps[hit, view, joint], spurious)
    return maps
