"""BlazePose over a bag's images, with the detection cache (``core.detectors.cache``) so reruns detect nothing."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["LazyDetector", "detect_bag"]


class LazyDetector:
    """BlazePose in static image mode, started at the first image that needs it: an all-cached run loads no model."""

    def __init__(self) -> None:
        self._detector = None

    def __call__(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(keypoints (17, 2) px, confidence (17,)) of one RGB image."""
        if self._detector is None:
            from mvpose_ros.core.detectors.blazepose import BlazePoseDetector

            self._detector = BlazePoseDetector(static_image_mode=True)
        det = self._detector.detect(image)
        return det.keypoints, det.confidence

    def close(self) -> None:
        if self._detector is not None:
            self._detector.close()
            self._detector = None

    def __enter__(self) -> LazyDetector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def detect_bag(bag: Path, cache: Path) -> tuple[object, np.ndarray, np.ndarray, np.ndarray]:
    """(rig, stamps (F,), points (F, V, 17, 2) px, confidence (F, V, 17)) of every frame of ``bag``.

    Detections already in ``cache`` (same stamp and camera) are reused; the cache is rewritten with all.
    """
    from mvpose_ros.core.detectors.cache import read_detection_cache, write_detection_cache
    from mvpose_ros.io.bag_reader import BagReader

    cached = read_detection_cache(cache)
    stamps = []
    with LazyDetector() as detect, BagReader(bag) as reader:
        rig = reader.rig
        for frame in reader.frames():
            stamps.append(frame.stamp_ns)
            for v, image in enumerate(frame.images):
                if (frame.stamp_ns, v) not in cached:
                    cached[(frame.stamp_ns, v)] = detect(image)
    write_detection_cache(cache, cached)
    V = len(rig)
    points = np.stack([[cached[(s, v)][0] for v in range(V)] for s in stamps]) if stamps else np.zeros((0, V, 17, 2))
    conf = np.stack([[cached[(s, v)][1] for v in range(V)] for s in stamps]) if stamps else np.zeros((0, V, 17))
    return rig, np.asarray(stamps, dtype=np.int64), points, conf
