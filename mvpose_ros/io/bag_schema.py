"""The layout of an mvpose dataset bag: topics, message types, frames and QoS.

Every converter (synthetic scenes, videos, datasets) writes this layout and
``BagReader`` reads it back. A bag is self-contained: it carries the rig.

Topics (``<i>`` = camera index in rig order, 0-based)::

    /cam_<i>/image_raw/compressed sensor_msgs/msg/CompressedImage  the default: JPEG, format
                                                           "rgb8; jpeg compressed bgr8" (image_transport's
                                                           ``compressed`` plugin), header.frame_id = camera
                                                           optical frame
    /cam_<i>/image_raw        sensor_msgs/msg/Image        instead, on request (``image_format="raw"``): rgb8
    /cam_<i>/camera_info      sensor_msgs/msg/CameraInfo   intrinsics, same stamps as the image
    /cam_<i>/keypoints_2d_gt  geometry_msgs/msg/PoseArray  optional 2D ground truth, camera optical frame:
                                                           position = (u px, v px, visibility), one pose
                                                           per joint (H36M order), identity orientation;
                                                           visibility 1 = seen, 0 = hidden by an occluder
                                                           or outside the image; NaN u, v = behind camera
    /human_pose_3d/ground_truth geometry_msgs/msg/PoseArray  optional, frame ``world``, metres, H36M joint
                                                           order, identity orientations, NaN = missing joint
    /humans_3d/ground_truth   geometry_msgs/msg/PoseArray  scenes of several people only: every person, blocks
                                                           of J poses per person in a fixed order (person k =
                                                           poses k*J .. k*J+J-1), frame ``world``, NaN = missing;
                                                           ``/human_pose_3d/ground_truth`` then holds person 0
    /cam_<i>/people_2d_gt     geometry_msgs/msg/PoseArray  scenes of several people only: (u px, v px,
                                                           visibility) of every person, blocks of J as above;
                                                           ``/cam_<i>/keypoints_2d_gt`` then holds person 0
    /tf_static                tf2_msgs/msg/TFMessage       world -> each camera's optical frame
                                                           (``Camera.pose_in_world``), once, at the start
    /rig/calibration          std_msgs/msg/String          the native rig YAML, once, at the start
    /dataset/metadata         std_msgs/msg/String          JSON {subject, action, subaction, fps, source, ...}
                                                           at the start and whenever it changes

A bag holds one of the two image topics per camera; readers take either (raw when a bag has both).

Timestamps (bag time and header stamps) are capture times. Every message of
one synchronized frame carries the same stamp; ``/tf_static``,
``/rig/calibration`` and the first ``/dataset/metadata`` carry the first
frame's stamp.

QoS is recorded the way ``ros2 bag record`` does (``offered_qos_profiles``):
``/tf_static`` and ``/rig/calibration`` are reliable + transient_local with
depth 1 (late joiners get them, as from a static broadcaster); everything else
is reliable + volatile, keep_last 10.
"""

from __future__ import annotations

from functools import lru_cache

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

__all__ = [
    "IMAGE_TYPE",
    "COMPRESSED_IMAGE_TYPE",
    "IMAGE_FORMATS",
    "CAMERA_INFO_TYPE",
    "POSE_ARRAY_TYPE",
    "TF_TYPE",
    "STRING_TYPE",
    "TF_STATIC_TOPIC",
    "RIG_TOPIC",
    "GT_3D_TOPIC",
    "METADATA_TOPIC",
    "IMAGE_ENCODING",
    "image_topic",
    "compressed_image_topic",
    "image_topics",
    "camera_info_topic",
    "keypoints_2d_topic",
    "PEOPLE_3D_TOPIC",
    "people_2d_topic",
    "topic_qos",
    "typestore",
]

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
#: How a bag stores its images: JPEG CompressedImage (the default) or raw rgb8 Image.
IMAGE_FORMATS = ("jpeg", "raw")
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
POSE_ARRAY_TYPE = "geometry_msgs/msg/PoseArray"
TF_TYPE = "tf2_msgs/msg/TFMessage"
STRING_TYPE = "std_msgs/msg/String"

TF_STATIC_TOPIC = "/tf_static"
RIG_TOPIC = "/rig/calibration"
GT_3D_TOPIC = "/human_pose_3d/ground_truth"
METADATA_TOPIC = "/dataset/metadata"
#: Every person's 3D ground truth in a scene of several people (blocks of J poses per person).
PEOPLE_3D_TOPIC = "/humans_3d/ground_truth"
IMAGE_ENCODING = "rgb8"

#: Topics latched like a static broadcaster's.
_LATCHED_TOPICS = (TF_STATIC_TOPIC, RIG_TOPIC)
#: rclcpp's "infinite" duration as rosbag2 records it.
_INFINITE = QosTime(sec=9223372036, nsec=854775807)
_DEFAULT = QosTime(sec=0, nsec=0)


def image_topic(index: int) -> str:
    """Image topic of camera ``index`` (0-based, rig order)."""
    return f"/cam_{index}/image_raw"


def compressed_image_topic(index: int) -> str:
    """CompressedImage topic of camera ``index`` (image_transport's name for the ``compressed`` transport)."""
    return f"{image_topic(index)}/compressed"


def image_topics(index: int) -> dict[str, str]:
    """{message type: topic} of camera ``index``'s images, raw first (the one readers prefer)."""
    return {IMAGE_TYPE: image_topic(index), COMPRESSED_IMAGE_TYPE: compressed_image_topic(index)}


def camera_info_topic(index: int) -> str:
    """CameraInfo topic of camera ``index``."""
    return f"/cam_{index}/camera_info"


def keypoints_2d_topic(index: int) -> str:
    """2D ground-truth topic of camera ``index``."""
    return f"/cam_{index}/keypoints_2d_gt"


def people_2d_topic(index: int) -> str:
    """Every person's 2D ground truth in camera ``index`` (scenes of several people)."""
    return f"/cam_{index}/people_2d_gt"


def _qos(depth: int, durability: QosDurability) -> Qos:
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability.RELIABLE,
        durability=durability,
        deadline=_INFINITE,
        lifespan=_INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_INFINITE,
        avoid_ros_namespace_conventions=False,
    )


def topic_qos(topic: str) -> Qos:
    """The offered QoS profile recorded for ``topic`` (see module docstring)."""
    if topic in _LATCHED_TOPICS:
        return _qos(1, QosDurability.TRANSIENT_LOCAL)
    return _qos(10, QosDurability.VOLATILE)


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The rosbags typestore used for every bag (newest ROS 2 distribution rosbags knows)."""
    for name in ("ROS2_KILTED", "ROS2_JAZZY", "ROS2_HUMBLE"):
        store = getattr(Stores, name, None)
        if store is not None:
            return get_typestore(store)
    return get_typestore(Stores.LATEST)  # pragma: no cover - very old rosbags
