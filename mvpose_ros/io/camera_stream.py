"""Live frames from one camera through OpenCV: a V4L2 device, an RTSP/HTTP stream, or a video file at its rate.

``CameraStream`` opens the source (``source_kind`` tells which) and hands out ``Frame`` s with their
*capture* stamp: for a device or a stream the wall-clock time right after ``grab()`` returned (the
frame was taken at most one frame period earlier; OpenCV exposes no portable driver stamp), for a
file its frame index over its frame rate after the moment it was opened, the file being paced to
that rate, so a file stands in for a camera. Stamps of one stream never go back, reopenings included.

``CaptureLoop`` keeps a stream alive: a failed open or read (a stream that dropped, a file that
ended) closes it and opens it again after a back-off that doubles from ``reconnect_min`` to
``reconnect_max`` s (``Backoff``), or stops there (``at_end='stop'``); a stream that delivers nothing
for ``stall_timeout`` s is reported stalled and reopened. It reports each event (opened, ended,
failed, stalled) to a callback, so the ROS node logs and counts them without knowing OpenCV.

``fit_camera`` decides what a frame of another size than the calibration means: the same optics at
another resolution (same aspect ratio within 1 %: the intrinsics are scaled, ``policy='scale'``), or
a different mode or camera (refused: no camera_info can be trusted, frames are dropped and counted
until the size is back). ``policy='refuse'`` refuses any other size.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.errors import MvposeError

__all__ = ["SOURCE_KINDS", "RESOLUTION_POLICIES", "Frame", "Backoff", "CameraStream", "CaptureLoop",
           "source_kind", "fit_camera"]

SOURCE_KINDS = ("device", "stream", "file")
RESOLUTION_POLICIES = ("scale", "refuse")
_DEVICE = re.compile(r"^(/dev/video\d+|\d+)$")
_STREAM = re.compile(r"^(rtsp|rtsps|http|https|udp|tcp|rtmp)://", re.IGNORECASE)
#: Aspect ratios this close (relative) are the same optics at another resolution.
ASPECT_TOLERANCE = 0.01


def source_kind(spec: str) -> str:
    """'device' (/dev/videoN or an index), 'stream' (rtsp://, http://, ...) or 'file'.

    Raises MvposeError naming the source when it is none of these (a file that does not exist).
    """
    spec = str(spec).strip()
    if _DEVICE.match(spec):
        return "device"
    if _STREAM.match(spec):
        return "stream"
    if Path(spec).is_file():
        return "file"
    raise MvposeError(f"camera source '{spec}' is not a /dev/videoN device, an rtsp:// or http:// stream, or a "
                      f"video file that exists")


def fit_camera(camera: Camera, width: int, height: int, policy: str = "scale") -> tuple[Camera | None, str]:
    """The calibrated ``camera`` for frames of ``width`` x ``height``: (camera, why) or (None, why refused)."""
    if policy not in RESOLUTION_POLICIES:
        raise MvposeError(f"parameter 'resolution_policy' must be one of {list(RESOLUTION_POLICIES)}, got '{policy}'")
    if (width, height) == (camera.width, camera.height):
        return camera, ""
    seen = f"frames are {width}x{height} but camera '{camera.name}' is calibrated at {camera.width}x{camera.height}"
    if policy == "refuse":
        return None, f"{seen} (resolution_policy 'refuse')"
    if abs((width / height) / (camera.width / camera.height) - 1.0) > ASPECT_TOLERANCE:
        return None, f"{seen}: another aspect ratio, so another sensor mode; recalibrate at this size"
    return camera.scaled(width / camera.width, height / camera.height), f"{seen}: intrinsics scaled"


@dataclass(frozen=True)
class Frame:
    """One captured image: (H, W, 3) uint8 RGB, capture stamp (ns, wall clock), its index since the open."""

    rgb: np.ndarray
    stamp_ns: int
    index: int

    @property
    def size(self) -> tuple[int, int]:
        return self.rgb.shape[1], self.rgb.shape[0]


class Backoff:
    """Delays between reconnection attempts: ``initial`` doubling up to ``maximum`` s; ``reset`` on success."""

    def __init__(self, initial: float = 0.1, maximum: float = 5.0) -> None:
        if not 0 < initial <= maximum:
            raise MvposeError(f"reconnect back-off needs 0 < reconnect_min <= reconnect_max, got {initial}, {maximum}")
        self.initial, self.maximum = float(initial), float(maximum)
        self.current = self.initial

    def next(self) -> float:
        delay, self.current = self.current, min(self.maximum, self.current * 2)
        return delay

    def reset(self) -> None:
        self.current = self.initial


class CameraStream:
    """One OpenCV capture of ``spec``; ``open`` (False on failure), ``read`` (a Frame, None at its end), ``close``.

    ``real_rate``: a file's frames are paced to its frame rate (else as fast as read). ``fps`` of a
    file without one in its header: ``fallback_fps``. ``start_ns``: the wall time (ns) of a file's first
    frame, so several files stand in for one synchronized rig (0: the moment it opens).
    """

    def __init__(self, spec: str, real_rate: bool = True, fallback_fps: float = 25.0, timeout: float = 5.0,
                 start_ns: int = 0) -> None:
        self.spec, self.kind = str(spec).strip(), source_kind(spec)
        self.start_ns = int(start_ns)  # a file's first frame is captured at this wall time (0: when opened)
        self.real_rate, self.fallback_fps, self.timeout_ms = real_rate, fallback_fps, max(1, round(timeout * 1000))
        self.capture: cv2.VideoCapture | None = None
        self.fps = 0.0
        self.index = 0
        self.last_stamp_ns: int | None = None
        self._origin_ns = self._origin_mono = 0.0

    def open(self) -> bool:
        """Open (or reopen) the source; False when OpenCV cannot."""
        self.close()
        if self.kind == "device":
            index = int(self.spec) if self.spec.isdigit() else self.spec
            capture = cv2.VideoCapture(index, cv2.CAP_V4L2)
        elif self.kind == "stream":  # a stalled stream makes grab() fail after the timeout instead of hanging
            capture = cv2.VideoCapture(self.spec, cv2.CAP_FFMPEG, [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, self.timeout_ms,
                                                                   cv2.CAP_PROP_READ_TIMEOUT_MSEC, self.timeout_ms])
        else:
            capture = cv2.VideoCapture(self.spec)
        if not capture.isOpened():
            capture.release()
            return False
        self.capture = capture
        fps = capture.get(cv2.CAP_PROP_FPS)
        self.fps = fps if fps and np.isfinite(fps) and 0 < fps < 1000 else self.fallback_fps
        self.index = 0
        now = time.time_ns()
        if self.last_stamp_ns is not None:  # a reopened stream goes on at least one period after its last frame
            now = max(now, self.last_stamp_ns + round(1e9 / self.fps))
        elif self.kind == "file" and self.start_ns:  # files standing in for one rig start together
            now = self.start_ns
        self._origin_ns, self._origin_mono = now, time.monotonic() + (now - time.time_ns()) * 1e-9
        return True

    def read(self) -> Frame | None:
        """The next frame with its capture stamp, or None when the source ended or failed (then ``open`` again)."""
        if self.capture is None:
            return None
        if self.kind == "file":
            stamp = self._origin_ns + round(self.index * 1e9 / self.fps)
            if self.real_rate:
                delay = self._origin_mono + self.index / self.fps - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            ok = self.capture.grab()
        else:
            ok = self.capture.grab()
            stamp = time.time_ns()
        ok, bgr = self.capture.retrieve() if ok else (False, None)
        if not ok or bgr is None or bgr.ndim != 3:
            return None
        if self.last_stamp_ns is not None and stamp <= self.last_stamp_ns:
            stamp = self.last_stamp_ns + 1  # a wall clock stepped back: stamps still never go back
        self.last_stamp_ns = stamp
        self.index += 1
        return Frame(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), stamp, self.index - 1)

    def close(self) -> None:
        if self.capture is not None:
            self.capture.release()
            self.capture = None


class CaptureLoop:
    """A thread reading ``stream`` and handing each Frame to ``on_frame``; reconnects, reports ``on_event``.

    ``on_event(kind, text)``: kind one of 'opened', 'ended', 'open_failed', 'stalled', 'resumed', 'stopped'.
    A stalled device or file is only reported; a stalled stream's read also fails after the stream's
    ``timeout`` (OpenCV's read timeout), which reopens it.
    ``at_end``: 'reopen' (a stream that drops or a file that ends is opened again after the back-off)
    or 'stop'. ``counts``: frames, opens, reconnects, stalls, open_failures.
    """

    def __init__(self, stream: CameraStream, on_frame: Callable[[Frame], None],
                 on_event: Callable[[str, str], None], backoff: Backoff, stall_timeout: float = 5.0,
                 at_end: str = "reopen") -> None:
        if at_end not in ("reopen", "stop"):
            raise MvposeError(f"parameter 'at_end' must be 'reopen' or 'stop', got '{at_end}'")
        if not stall_timeout > 0:
            raise MvposeError(f"parameter 'stall_timeout' must be > 0 s, got {stall_timeout}")
        self.stream, self.on_frame, self.on_event = stream, on_frame, on_event
        self.backoff, self.stall_timeout, self.at_end = backoff, float(stall_timeout), at_end
        self.counts = {"frames": 0, "opens": 0, "reconnects": 0, "stalls": 0, "open_failures": 0}
        self.state = "starting"
        self.last_frame = time.monotonic()
        self.stopped_at: float | None = None  # monotonic time the capture thread ended
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"capture {stream.spec}", daemon=True)

    def start(self) -> CaptureLoop:
        self._thread.start()
        return self

    @property
    def finished(self) -> bool:
        return not self._thread.is_alive()

    def stop(self, timeout: float = 3.0) -> None:
        self._stop.set()
        self._thread.join(timeout)

    def check_stall(self, now: float | None = None) -> bool:
        """True (reported once per stall) when a streaming source gave no frame for ``stall_timeout`` s."""
        now = time.monotonic() if now is None else now
        if self.state == "streaming" and now - self.last_frame > self.stall_timeout:
            self.state = "stalled"
            self.counts["stalls"] += 1
            self.on_event("stalled", f"no frame from '{self.stream.spec}' for {now - self.last_frame:.1f} s")
            return True
        return False

    def _open(self) -> bool:
        while not self._stop.is_set():
            if self.stream.open():
                self.counts["opens"] += 1
                self.counts["reconnects"] += self.counts["opens"] > 1
                self.backoff.reset()
                self.state, self.last_frame = "streaming", time.monotonic()
                self.on_event("opened", f"opened '{self.stream.spec}' ({self.stream.kind}, {self.stream.fps:.2f} fps)")
                return True
            self.counts["open_failures"] += 1
            delay = self.backoff.next()
            self.state = "reconnecting"
            self.on_event("open_failed", f"cannot open '{self.stream.spec}'; retrying in {delay:.1f} s")
            self._stop.wait(delay)
        return False

    def _run(self) -> None:
        try:
            while not self._stop.is_set() and self._open():
                while not self._stop.is_set():
                    frame = self.stream.read()
                    if frame is None:
                        break
                    self.counts["frames"] += 1
                    self.last_frame = time.monotonic()
                    if self.state == "stalled":
                        self.on_event("resumed", f"'{self.stream.spec}' delivers frames again")
                    self.state = "streaming"
                    self.on_frame(frame)
                self.stream.close()
                if self._stop.is_set():
                    break
                if self.at_end == "stop":
                    self.on_event("ended", f"'{self.stream.spec}' ended after {self.counts['frames']} frames")
                    break
                delay = self.backoff.next()
                self.state = "reconnecting"
                self.on_event("ended", f"'{self.stream.spec}' dropped or ended; reopening in {delay:.1f} s")
                self._stop.wait(delay)
        finally:
            self.stream.close()
            self.state, self.stopped_at = "stopped", time.monotonic()
            self.on_event("stopped", f"capture of '{self.stream.spec}' stopped")
