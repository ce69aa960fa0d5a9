"""Messages of the 3D pose outputs: PoseArray, MarkerArray (RViz) and the per-joint confidence.

``/human_pose_3d`` (geometry_msgs/PoseArray): one pose per joint in skeleton order (H36M17), frame
``world``, metres, identity orientations; a joint the estimate could not place has NaN x, y, z (so
the array length and order never change). ``/human_pose_3d/markers`` (visualization_msgs/MarkerArray):
a DELETEALL marker, then the joints as one SPHERE_LIST (coloured by confidence, red = 0 to green = 1)
and the bones as one LINE_LIST; NaN joints and their bones are left out. ``/human_pose_3d/confidence``
(std_msgs/Float32MultiArray, which has no header): ``data`` = J confidences in [0, 1]; ``layout.dim[0]``
= ('joints', J, J) and ``layout.dim[1].label`` = 'stamp_ns=<capture stamp in ns>' (size 1) ties it to
the PoseArray of the same stamp. ``/human_pose_3d/std`` (the same layout): each joint's per-axis standard
deviation in metres from the RPSM's objective (``core.pose3d.uncertainty``); NaN where it is unknown
(triangulation, a joint not placed).
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Pose, PoseArray
from std_msgs.msg import ColorRGBA, Float32MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.ros.sync import ns_to_stamp

__all__ = ["pose_array", "pose_array_to_numpy", "pose_markers", "confidence_message", "confidence_stamp_ns",
           "std_message", "PosePublishers"]

_STAMP_LABEL = "stamp_ns="


def pose_array(joints: np.ndarray, stamp, frame_id: str = "world") -> PoseArray:
    """(J, 3) metres -> PoseArray (NaN joints keep NaN positions; identity orientations)."""
    msg = PoseArray()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    for x, y, z in np.asarray(joints, dtype=np.float64).reshape(-1, 3).tolist():
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = x, y, z
        pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def pose_array_to_numpy(msg: PoseArray) -> np.ndarray:
    """PoseArray positions as (N, 3) float64."""
    return np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses], dtype=np.float64).reshape(-1, 3)


def _point(xyz) -> Point:
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def _marker(kind: int, ident: int, stamp, frame_id: str, scale: float, ns: str) -> Marker:
    marker = Marker(type=kind, id=ident, action=Marker.ADD, ns=ns, frame_locked=False)
    marker.header.stamp, marker.header.frame_id = stamp, frame_id
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = scale
    marker.lifetime = Duration(sec=1)
    return marker


def pose_markers(joints: np.ndarray, confidence: np.ndarray | None, stamp, frame_id: str = "world",
                 skeleton: Skeleton = H36M17, joint_size: float = 0.05, bone_width: float = 0.02) -> MarkerArray:
    """(J, 3) metres (+ (J,) confidence) -> MarkerArray: DELETEALL, joints SPHERE_LIST, bones LINE_LIST."""
    joints = np.asarray(joints, dtype=np.float64).reshape(-1, 3)
    finite = np.all(np.isfinite(joints), axis=-1)
    conf = np.ones(len(joints)) if confidence is None else np.nan_to_num(np.asarray(confidence, np.float64))
    clear = Marker(action=Marker.DELETEALL)
    clear.header.stamp, clear.header.frame_id = stamp, frame_id
    spheres = _marker(Marker.SPHERE_LIST, 0, stamp, frame_id, joint_size, "joints")
    for j in np.flatnonzero(finite):
        c = float(np.clip(conf[j], 0.0, 1.0))
        spheres.points.append(_point(joints[j]))
        spheres.colors.append(ColorRGBA(r=1.0 - c, g=c, b=0.1, a=1.0))
    spheres.color = ColorRGBA(r=0.2, g=0.9, b=0.2, a=1.0)
    lines = _marker(Marker.LINE_LIST, 1, stamp, frame_id, bone_width, "bones")
    lines.scale.y = lines.scale.z = 0.0
    lines.color = ColorRGBA(r=0.2, g=0.6, b=1.0, a=1.0)
    for parent, child in skeleton.edges:
        if finite[parent] and finite[child]:
            lines.points += [_point(joints[parent]), _point(joints[child])]
    return MarkerArray(markers=[clear, spheres, lines])


def confidence_message(confidence: np.ndarray, stamp_ns: int) -> Float32MultiArray:
    """(J,) confidences -> Float32MultiArray carrying the capture stamp in its layout (module docstring)."""
    values = [float(v) if math.isfinite(v) else 0.0 for v in np.asarray(confidence, np.float64).ravel()]
    msg = Float32MultiArray(data=values)
    msg.layout.dim = [MultiArrayDimension(label="joints", size=len(values), stride=len(values)),
                      MultiArrayDimension(label=f"{_STAMP_LABEL}{int(stamp_ns)}", size=1, stride=1)]
    return msg


def std_message(std: np.ndarray, stamp_ns: int) -> Float32MultiArray:
    """(J,) per-joint std (metres) -> the confidence's layout, NaN kept (unknown)."""
    msg = confidence_message(np.nan_to_num(std, nan=0.0), stamp_ns)
    msg.data = [float(v) for v in np.asarray(std, np.float64).ravel()]
    return msg


def confidence_stamp_ns(msg: Float32MultiArray) -> int | None:
    """The capture stamp (ns) of a confidence message, None when it carries none."""
    for dim in msg.layout.dim:
        if dim.label.startswith(_STAMP_LABEL):
            return int(dim.label[len(_STAMP_LABEL):])
    return None


class PosePublishers:
    """The 3D stage's outputs on ``/human_pose_3d``, ``.../markers`` and ``.../confidence``, all with one stamp.

    The markers are built only while somebody subscribes to them: they are for viewers.
    """

    def __init__(self, node, frame_id: str, qos) -> None:
        self.frame_id = frame_id
        self.poses = node.create_publisher(PoseArray, "/human_pose_3d", qos)
        self.markers = node.create_publisher(MarkerArray, "/human_pose_3d/markers", qos)
        self.confidence = node.create_publisher(Float32MultiArray, "/human_pose_3d/confidence", qos)
        self.std = node.create_publisher(Float32MultiArray, "/human_pose_3d/std", qos)

    def publish(self, joints: np.ndarray, confidence: np.ndarray, stamp_ns: int,
                std: np.ndarray | None = None) -> None:
        stamp = ns_to_stamp(stamp_ns)
        self.poses.publish(pose_array(joints, stamp, self.frame_id))
        if self.markers.get_subscription_count():
            self.markers.publish(pose_markers(joints, confidence, stamp, self.frame_id))
        self.confidence.publish(confidence_message(confidence, stamp_ns))
        if std is not None:
            self.std.publish(std_message(std, stamp_ns))
