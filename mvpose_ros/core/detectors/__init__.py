"""2D keypoint detectors for real images (optional dependencies, imported lazily).

``blazepose``: MediaPipe BlazePose (one person per image, CPU, offline), mapped to H36M17.
"""

from mvpose_ros.core.detectors.blazepose import (
    BlazePoseDetector,
    BlazePoseHeatmapSource,
    Detection,
    detect_images,
    iter_video_frames,
    keypoints_to_heatmaps,
)

__all__ = [
    "BlazePoseDetector",
    "BlazePoseHeatmapSource",
    "Detection",
    "detect_images",
    "iter_video_frames",
    "keypoints_to_heatmaps",
]
