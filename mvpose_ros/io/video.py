"""Synchronized videos plus a calibration into a bag (layout: ``bag_schema``).

Video ``i`` is camera ``i`` of the rig (any format ``load_rig`` reads). Per
video frame offsets drop the first frames of a video that started early, so
frame ``k`` of the bag is frame ``k + offsets[i]`` of video ``i``; conversion
stops at the end of the shortest video. Stamps are ``start_time + k / fps``
with ``fps`` from the first video unless given.

A video a few pixels smaller or larger than its calibrated image (a sensor
window encoded 1080 wide for a 1088-wide calibration) is taken as cropped at
the right/bottom edge: the camera keeps K and takes the video's size
(``with_image_sizes``). A larger mismatch is an error.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from mvpose_ros.core.calibration import load_rig, with_image_sizes
from mvpose_ros.core.geometry.camera import CameraRig
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.bag_writer import BagWriter
from mvpose_ros.io.image_codec import DEFAULT_JPEG_QUALITY

__all__ = ["open_videos", "fit_rig_to_videos", "convert_videos", "MAX_CROP_FRACTION"]

#: Largest size difference (fraction of the calibrated size) taken as an edge crop.
MAX_CROP_FRACTION = 0.02


def open_videos(paths: Sequence[str | Path]) -> list[cv2.VideoCapture]:
    """Open every video; MvposeError naming the file that is missing or unreadable."""
    captures = []
    for path in paths:
        path = Path(path)
        if not path.is_file():
            raise MvposeError(f"video '{path}' does not exist")
        capture = cv2.VideoCapture(str(path))
        if not capture.isOpened():
            raise MvposeError(f"video '{path}' cannot be opened (not a video OpenCV can decode)")
        captures.append(capture)
    return captures


def fit_rig_to_videos(rig: CameraRig, sizes: Sequence[tuple[int, int]], videos: Sequence[str | Path]) -> CameraRig:
    """The rig with each camera's size set to its video's (width, height) when they differ by an edge crop."""
    adopted = {}
    for camera, (width, height), video in zip(rig, sizes, videos):
        if (width, height) == (camera.width, camera.height):
            continue
        if (abs(width - camera.width) > MAX_CROP_FRACTION * camera.width
                or abs(height - camera.height) > MAX_CROP_FRACTION * camera.height):
            raise MvposeError(
                f"video '{video}' is {width}x{height} but camera '{camera.name}' is calibrated for "
                f"{camera.width}x{camera.height}; resize the video or give a calibration for this size"
            )
        adopted[camera.name] = (width, height)
    return with_image_sizes(rig, adopted) if adopted else rig


def _parse_offsets(offsets: Sequence[int] | None, count: int) -> list[int]:
    if offsets is None:
        return [0] * count
    offsets = [int(o) for o in offsets]
    if len(offsets) != count or any(o < 0 for o in offsets):
        raise MvposeError(f"parameter 'offsets' needs {count} non-negative frame counts (one per video), got {offsets}")
    return offsets


def convert_videos(
    calibration: str | Path | CameraRig,
    videos: Sequence[str | Path],
    out: str | Path,
    offsets: Sequence[int] | None = None,
    max_frames: int | None = None,
    fps: float | None = None,
    start_time: float = 0.0,
    storage: str = "sqlite3",
    compression: str = "none",
    image_format: str = "jpeg",
    jpeg_quality: int = DEFAULT_JPEG_QUALITY,
    progress: bool = False,
    metadata: dict | None = None,
    joints_3d: np.ndarray | None = None,
) -> tuple[int, CameraRig]:
    """Write the synchronized frames of ``videos`` into a bag at ``out``; returns (frames written, rig used).

    ``joints_3d`` (F, J, 3) world metres, optional: ground truth of bag frame k is
    ``joints_3d[k]`` (frames past F get none). Raises MvposeError naming the
    video, camera or parameter that is wrong.
    """
    rig = calibration if isinstance(calibration, CameraRig) else load_rig(calibration)
    if len(videos) != len(rig):
        raise MvposeError(f"got {len(videos)} videos for a calibration of {len(rig)} cameras ({', '.join(rig.names)})")
    offsets = _parse_offsets(offsets, len(videos))
    captures = open_videos(videos)
    try:
        first = []
        for capture, offset, video in zip(captures, offsets, videos):
            for _ in range(offset):
                capture.grab()
            ok, frame = capture.read()
            if not ok:
                raise MvposeError(f"video '{video}' has no frame after offset {offset}")
            first.append(frame)
        rig = fit_rig_to_videos(rig, [(f.shape[1], f.shape[0]) for f in first], videos)
        rate = float(fps) if fps else float(captures[0].get(cv2.CAP_PROP_FPS) or 0.0)
        if not np.isfinite(rate) or rate <= 0:
            raise MvposeError(f"video '{videos[0]}' reports no frame rate; give parameter 'fps'")
        counts = [int(c.get(cv2.CAP_PROP_FRAME_COUNT)) - o for c, o in zip(captures, offsets)]
        total = min(counts) if min(counts) > 0 else None
        if max_frames is not None:
            total = min(total or max_frames, max_frames)
        info = {"subject": "", "action": Path(videos[0]).parent.name, "subaction": "", "fps": rate,
                "source": "videos " + ", ".join(Path(v).name for v in videos), "offsets": offsets}
        info.update(metadata or {})
        if joints_3d is not None:
            joints_3d = np.asarray(joints_3d, dtype=np.float64)
            if joints_3d.ndim != 3 or joints_3d.shape[2] != 3:
                raise MvposeError(f"parameter 'joints_3d' must be (F, J, 3), got {joints_3d.shape}")
        with BagWriter(out, rig, storage=storage, compression=compression, with_3d=joints_3d is not None,
                       image_format=image_format, jpeg_quality=jpeg_quality,
                       progress=progress, total_frames=total) as writer:
            frames, k = first, 0
            while frames is not None and (max_frames is None or k < max_frames):
                images = [cv2.cvtColor(f, cv2.COLOR_BGR2RGB) for f in frames]
                for image, camera, video in zip(images, rig, videos):
                    if image.shape[:2] != (camera.height, camera.width):
                        raise MvposeError(f"video '{video}' changes size at frame {k} to "
                                          f"{image.shape[1]}x{image.shape[0]}")
                truth = joints_3d[k] if joints_3d is not None and k < len(joints_3d) else None
                writer.write_frame(int(round((start_time + k / rate) * 1e9)), images, truth, metadata=info)
                k += 1
                frames = _read_all(captures)
            written = writer.frames_written
    finally:
        for capture in captures:
            capture.release()
    return written, rig


def _read_all(captures: Sequence[cv2.VideoCapture]) -> list[np.ndarray] | None:
    """The next frame of every video, or None when any has ended."""
    frames = []
    for capture in captures:
        ok, frame = capture.read()
        if not ok:
            return None
        frames.append(frame)
    return frames
