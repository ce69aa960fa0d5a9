"""2D keypoint detectors for real images (optional dependencies, imported lazily).

``blazepose``: MediaPipe BlazePose (one person per image, CPU, offline), mapped to H36M17.
``multi_person``: several people per image from BlazePose's own models run directly with LiteRT
(``pose_detector``: person detector; ``pose_landmarks``: landmark model and its heatmaps; ``litert``: loading).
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
