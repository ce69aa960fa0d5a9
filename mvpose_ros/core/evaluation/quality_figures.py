"""The figures of ``mvpose quality``: per view, the reprojected skeleton over a kept image with the
detections joined to it by red residual lines (``quality.draw_overlay``); a 3D plot of those frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpose_ros.core.evaluation.quality import draw_overlay
from mvpose_ros.core.skeleton import H36M17

__all__ = ["OVERLAY_HEIGHT", "write_overlay", "write_quality_figures"]

#: Overlays taller than this (px) are scaled down.
OVERLAY_HEIGHT = 960


def write_quality_figures(out: Path, evidence: dict) -> list[str]:
    """Per-view overlays of the evidence's kept frames and one 3D plot of them in ``out``; the file names.

    ``evidence`` is ``io.evidence.read_evidence``'s dict (rig, poses, points, images by frame index).
    """
    written = []
    rig, poses = evidence["rig"], evidence["poses"]
    for f, images in sorted(evidence["images"].items()):
        projected = rig.project(poses[f])  # (V, J, 2)
        for v, image in enumerate(images):
            if image is None:
                continue
            overlay = draw_overlay(image, projected[v], evidence["points"][f, v])
            written.append(write_overlay(out, f"overlay_f{f:04d}_{rig[v].name}", overlay))
    if evidence["images"]:
        written.append(_plot_3d(out / "poses_3d.png", poses, sorted(evidence["images"])))
    return written


def write_overlay(out: Path, stem: str, overlay: np.ndarray) -> str:
    """``overlay`` (RGB) as ``out/<stem>.png``, at most ``OVERLAY_HEIGHT`` rows high; the file name.

    ``stem`` holds camera names read from files, so it is checked to stay inside ``out``.
    """
    import cv2

    from mvpose_ros.core.safe_load import child_path

    scale = min(1.0, OVERLAY_HEIGHT / overlay.shape[0])
    if scale < 1.0:
        overlay = cv2.resize(overlay, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    name = child_path(out, stem, ".png", "camera name")
    cv2.imwrite(str(name), cv2.cvtColor(overlay, cv2.COLOR_RGB2BGR))
    return name.name


def _plot_3d(path: Path, poses: np.ndarray, frames: list[int]) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(4 * len(frames), 4))
    for k, f in enumerate(frames):
        ax = fig.add_subplot(1, len(frames), k + 1, projection="3d")
        for parent, child in H36M17.edges:
            seg = poses[f, [parent, child]]
            if np.isfinite(seg).all():
                ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="C0" if H36M17.joint_names[child][0] == "l" else "C1")
        finite = poses[f][np.isfinite(poses[f]).all(axis=1)]
        if finite.size:
            centre, half = finite.mean(axis=0), max(0.5, float(np.ptp(finite, axis=0).max()) / 2)
            ax.set(xlim=(centre[0] - half, centre[0] + half), ylim=(centre[1] - half, centre[1] + half),
                   zlim=(centre[2] - half, centre[2] + half))
        ax.set_title(f"frame {f}")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path.name
