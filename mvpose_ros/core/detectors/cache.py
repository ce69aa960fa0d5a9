"""A cache of per-image 2D detections, so slow detectors run once per (stamp, view) across tools."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpose_ros.core.safe_load import load_npz
from mvpose_ros.errors import MvposeError

__all__ = ["read_detection_cache", "write_detection_cache"]


def read_detection_cache(path: Path | None) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]:
    """Cached detections keyed by (stamp ns, view): (keypoints (J, 2) px, confidence (J,)); {} without a file."""
    if path is None or not path.exists():
        return {}
    try:
        data = load_npz(path, "detections cache")
        keys, points, conf = data["keys"], data["points"], data["confidence"]
    except (MvposeError, KeyError) as exc:
        raise MvposeError(f"detections cache '{path}' is not readable ({exc}); delete it to rebuild") from exc
    return {(int(s), int(v)): (p, c) for (s, v), p, c in zip(keys, points, conf)}


def write_detection_cache(path: Path, cached: dict) -> None:
    """Write ``cached`` (as read_detection_cache returns it) as a pickle-free .npz."""
    keys = sorted(cached)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, keys=np.asarray(keys, dtype=np.int64).reshape(-1, 2),
                        points=np.stack([cached[k][0] for k in keys]) if keys else np.zeros((0, 17, 2)),
                        confidence=np.stack([cached[k][1] for k in keys]) if keys else np.zeros((0, 17)))
