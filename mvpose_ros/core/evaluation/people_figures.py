"""The per-person figures of ``mvpose quality`` on a people-graph recording: per view, every track's
reprojected skeleton over the image, its own matched detections joined to it by red residual lines
(``quality.draw_overlay``) and an 'id <track>' label above its head.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpose_ros.core.evaluation.quality import draw_overlay
from mvpose_ros.core.evaluation.quality_figures import write_overlay
from mvpose_ros.core.geometry.camera import CameraRig

__all__ = ["write_people_figures"]


def _label(image: np.ndarray, projected: np.ndarray, track: int) -> None:
    """'id <track>' above the highest finite projected joint (in place)."""
    import cv2

    ok = np.isfinite(projected).all(axis=-1) & (np.abs(projected) < 1e5).all(axis=-1)
    if not ok.any():
        return
    top = projected[ok][np.argmin(projected[ok][:, 1])]
    size = max(0.5, image.shape[0] / 800)
    cv2.putText(image, f"id {track}", (int(top[0]), max(0, int(top[1] - 12 * size))), cv2.FONT_HERSHEY_SIMPLEX,
                size, (255, 255, 0), max(1, round(2 * size)), cv2.LINE_AA)


def write_people_figures(out: Path, rig: CameraRig, tracks: dict, images: dict[int, list]) -> list[str]:
    """Per kept set and view, ``people_f<set>_<camera>.png`` in ``out``; the file names.

    ``tracks``: ``people_quality.person_evidence``'s dict; ``images``: {set index: [V RGB images or None]}.
    """
    written = []
    for f, views in sorted(images.items()):
        people = [(track, ev["poses"][k], ev["points"][k]) for track, ev in tracks.items()
                  for k in np.flatnonzero(ev["frames"] == f)]
        for v, image in enumerate(views):
            if image is None:
                continue
            overlay = image
            for track, pose, points in people:
                projected = rig[v].project(pose)
                overlay = draw_overlay(overlay, projected, points[v])
                _label(overlay, projected, track)
            written.append(write_overlay(out, f"people_f{f:04d}_{rig[v].name}", overlay))
    return written
