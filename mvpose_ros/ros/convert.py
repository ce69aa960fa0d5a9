"""ROS 2 messages <-> core types: CameraInfo <-> Camera, Image <-> numpy.

Only this package (``mvpose_ros.ros``) touches message classes; the core sees
plain arrays and ``Camera`` objects.
"""

from __future__ import annotations

import array
import re

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import CameraInfo, Image

from mvpose_ros.core.geometry.camera import Camera
from mvpose_ros.errors import MvposeError

__all__ = [
    "camera_to_camera_info",
    "camera_info_to_camera",
    "check_image_layout",
    "image_to_array",
    "array_to_image",
    "stamp_to_seconds",
    "seconds_to_stamp",
]

#: Encodings we read and write: name -> (numpy dtype, channels or None for the NCn family).
_FIXED_ENCODINGS = {
    "rgb8": (np.uint8, 3),
    "bgr8": (np.uint8, 3),
    "rgba8": (np.uint8, 4),
    "bgra8": (np.uint8, 4),
    "mono8": (np.uint8, 1),
    "mono16": (np.uint16, 1),
}
_MULTI_CHANNEL = re.compile(r"^(8U|16U|32F|64F)C(\d+)$")
_MULTI_DTYPES = {"8U": np.uint8, "16U": np.uint16, "32F": np.float32, "64F": np.float64}


def stamp_to_seconds(stamp: Time) -> float:
    """builtin_interfaces/Time -> float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(seconds: float) -> Time:
    """Float seconds -> builtin_interfaces/Time (rounded to the nanosecond)."""
    total = round(seconds * 1e9)
    return Time(sec=int(total // 1_000_000_000), nanosec=int(total % 1_000_000_000))


def camera_to_camera_info(camera: Camera, stamp: Time | None = None) -> CameraInfo:
    """Intrinsics of ``camera`` as a CameraInfo; the world pose travels separately (rig file)."""
    fields = camera.to_camera_info()
    msg = CameraInfo()
    msg.header.frame_id = fields["frame_id"]
    if stamp is not None:
        msg.header.stamp = stamp
    msg.width, msg.height = fields["width"], fields["height"]
    msg.distortion_model = fields["distortion_model"]
    msg.d = [float(v) for v in fields["d"]]
    msg.k = [float(v) for v in fields["k"]]
    msg.r = [float(v) for v in fields["r"]]
    msg.p = [float(v) for v in fields["p"]]
    return msg


def camera_info_to_camera(msg: CameraInfo, pose_source: Camera, topic: str = "camera_info") -> Camera:
    """CameraInfo intrinsics combined with the world pose (R, t) of ``pose_source`` (from the rig).

    Raises MvposeError naming ``topic`` when the message is malformed.
    """
    info = {
        "width": msg.width,
        "height": msg.height,
        "distortion_model": msg.distortion_model,
        "d": list(msg.d),
        "k": list(msg.k),
        "frame_id": msg.header.frame_id or pose_source.frame_id,
    }
    return Camera.from_camera_info(info, pose_source.R, pose_source.t, name=pose_source.name, source=topic)


def _encoding_layout(encoding: str, topic: str) -> tuple[np.dtype, int]:
    if encoding in _FIXED_ENCODINGS:
        dtype, channels = _FIXED_ENCODINGS[encoding]
        return np.dtype(dtype), channels
    match = _MULTI_CHANNEL.match(encoding)
    if match:
        return np.dtype(_MULTI_DTYPES[match.group(1)]), int(match.group(2))
    raise MvposeError(f"{topic}: unsupported image encoding '{encoding}'")


def check_image_layout(encoding: str, width: int, height: int, step: int, is_bigendian: int, data_size: int,
                       topic: str = "image") -> tuple[np.dtype, int, int]:
    """The (dtype in the message's byte order, channels, row bytes) of an Image's fields.

    Shared by ``image_to_array`` and the serialized-image path of the sync node, so both refuse the
    same messages. Raises MvposeError naming ``topic`` on an unknown encoding or a size that
    disagrees with the data.
    """
    dtype, channels = _encoding_layout(encoding, topic)
    dtype = dtype.newbyteorder(">" if is_bigendian else "<")
    row_bytes = width * channels * dtype.itemsize
    if height == 0 or width == 0:
        raise MvposeError(f"{topic}: image has zero size ({width}x{height})")
    if step < row_bytes or data_size < step * height:
        raise MvposeError(f"{topic}: image data ({data_size} bytes, step {step}) does not hold "
                          f"{width}x{height} {encoding}")
    return dtype, channels, row_bytes


def image_to_array(msg: Image, topic: str = "image") -> np.ndarray:
    """sensor_msgs/Image -> (H, W, C) array (a view of the message buffer where possible).

    Raises MvposeError naming ``topic`` on an unknown encoding or a size that disagrees with the data.
    """
    dtype, channels, row_bytes = check_image_layout(msg.encoding, msg.width, msg.height, msg.step,
                                                    msg.is_bigendian, len(msg.data), topic)
    buffer = np.frombuffer(msg.data, dtype=np.uint8, count=msg.step * msg.height).reshape(msg.height, msg.step)
    pixels = buffer[:, :row_bytes].view(dtype).reshape(msg.height, msg.width, channels)
    return pixels.astype(dtype.newbyteorder("="), copy=False)


def array_to_image(pixels: np.ndarray, encoding: str, frame_id: str = "", stamp: Time | None = None) -> Image:
    """(H, W[, C]) array -> sensor_msgs/Image, filling ``data`` as an array.array (rclpy's fast path)."""
    pixels = np.ascontiguousarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    dtype, channels = _encoding_layout(encoding, "array_to_image")
    if pixels.ndim != 3 or pixels.shape[2] != channels:
        raise MvposeError(f"array_to_image: array of shape {pixels.shape} does not fit encoding '{encoding}'")
    pixels = pixels.astype(dtype, copy=False)
    msg = Image()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.height, msg.width = pixels.shape[:2]
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = msg.width * channels * dtype.itemsize
    data = array.array("B")
    data.frombytes(memoryview(pixels).cast("B"))  # one copy (array.array(b, tobytes()) makes two)
    msg.data = data
    return msg
