"""camera_node's parts: its parameters, the rig camera it stands for, and the messages of one captured frame.

A frame goes out as ``<camera>/image_raw/compressed`` (sensor_msgs/CompressedImage, JPEG, format
``"rgb8; jpeg compressed bgr8"`` as image_transport's compressed plugin and the converters write it)
and ``<camera>/camera_info`` (the rig camera's intrinsics at the frame's size), both stamped with the
capture stamp and the rig camera's optical ``frame_id``, so the graph's nodes find its world pose in
the rig by frame_id. ``FrameFitter`` keeps the camera_info matching the frames (``io.camera_stream.
fit_camera``: scaled for the same optics at another resolution, refused otherwise) and says when that
changed, so the node logs a resolution change once, not per frame.
"""

from __future__ import annotations

import re

from sensor_msgs.msg import CameraInfo, CompressedImage

from mvpose_ros.core.geometry.camera import Camera, CameraRig
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.camera_stream import RESOLUTION_POLICIES, Frame, fit_camera
from mvpose_ros.io.image_codec import DEFAULT_JPEG_QUALITY, JPEG_FORMAT, encode_jpeg
from mvpose_ros.ros.convert import camera_to_camera_info
from mvpose_ros.ros.params import ParamSpec
from mvpose_ros.ros.sync import camera_topics, ns_to_stamp

__all__ = ["CAMERA_PARAMS", "rig_camera", "FrameFitter", "frame_messages"]

#: Parameters of camera_node.
CAMERA_PARAMS = (
    ParamSpec("source", "str", "", "/dev/videoN (V4L2), an rtsp:// or http:// stream, or a video file"),
    ParamSpec("camera", "str", "cam_0", "camera namespace: publishes <camera>/image_raw/compressed + camera_info"),
    ParamSpec("rig_file", "str", "", "rig file (any core.calibration format) or shipped rig name"),
    ParamSpec("rig_camera", "str", "", "the rig camera's name or index (empty: the <i> of a cam_<i> namespace)"),
    ParamSpec("jpeg_quality", "int", DEFAULT_JPEG_QUALITY, "JPEG quality of the published images", 1, 100),
    ParamSpec("real_rate", "bool", True, "a video file is played at its own frame rate (else as fast as read)"),
    ParamSpec("start_ns", "int", 0, "a video file's first frame is captured at this wall time, ns since the epoch "
              "(files of one rig start together); 0 = when opened", 0),
    ParamSpec("at_end", "str", "reopen", "a stream that drops or a file that ends: reopen (back-off) or stop",
              choices=("reopen", "stop")),
    ParamSpec("reconnect_min", "float", 0.1, "first reconnection delay (s), doubling per failure", 0.001, 60.0),
    ParamSpec("reconnect_max", "float", 5.0, "longest reconnection delay (s)", 0.001, 3600.0),
    ParamSpec("stall_timeout", "float", 5.0, "no frame this long: stalled (reported; a stream is reopened) (s)",
              0.01, 3600.0),
    ParamSpec("resolution_policy", "str", "scale", "frames of another size than the rig's: scale the "
              "intrinsics when the aspect ratio matches (else refuse), or refuse any", choices=RESOLUTION_POLICIES),
    ParamSpec("status_period", "float", 1.0, "period of the JSON status on <camera>/camera_status (s)", 0.01, 3600.0),
)

_INDEXED = re.compile(r"^cam_(\d+)$")


def rig_camera(rig: CameraRig, wanted: str, namespace: str) -> Camera:
    """The rig camera named or numbered ``wanted`` (empty: the index of a ``cam_<i>`` ``namespace``).

    Raises MvposeError naming parameter 'rig_camera' when there is no such camera.
    """
    names = [c.name for c in rig]
    key = wanted or (_INDEXED.match(namespace).group(1) if _INDEXED.match(namespace) else "")
    if not key:
        raise MvposeError(f"parameter 'rig_camera': camera '{namespace}' is not cam_<i>; name its rig camera "
                          f"(one of {names})")
    if key in names:
        return rig[names.index(key)]
    if key.isdigit() and int(key) < len(rig):
        return rig[int(key)]
    raise MvposeError(f"parameter 'rig_camera': the rig has no camera '{key}' (cameras {names}, or 0..{len(rig) - 1})")


class FrameFitter:
    """The camera_info for frames of each size (``fit_camera``), built once per size; ``changed`` tells news."""

    def __init__(self, camera: Camera, policy: str) -> None:
        self.camera, self.policy = camera, policy
        self.size: tuple[int, int] | None = None
        self.fitted: Camera | None = None
        self.why = ""
        self.info: CameraInfo | None = None

    def fit(self, size: tuple[int, int]) -> bool:
        """Bring the fit up to frames of ``size`` (w, h); True when the size changed (the node logs ``why``)."""
        if size == self.size:
            return False
        self.size = size
        self.fitted, self.why = fit_camera(self.camera, size[0], size[1], self.policy)
        self.info = None if self.fitted is None else camera_to_camera_info(self.fitted)
        return True


def frame_messages(frame: Frame, info: CameraInfo, quality: int) -> tuple[CompressedImage, CameraInfo]:
    """(CompressedImage JPEG, CameraInfo) of one frame, both stamped with its capture stamp and info's frame_id."""
    stamp = ns_to_stamp(frame.stamp_ns)
    image = CompressedImage(format=JPEG_FORMAT, data=encode_jpeg(frame.rgb, quality))
    image.header.stamp, image.header.frame_id = stamp, info.header.frame_id
    info.header.stamp = stamp
    return image, info


def topics(camera: str) -> dict[str, str]:
    """camera_node's topic names (relative): the ones sync_node reads, plus its status."""
    names = camera_topics(camera)
    return {"compressed": names["compressed"], "info": names["info"], "status": f"{camera}/camera_status"}
