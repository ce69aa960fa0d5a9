"""Messages of the people graph, all standard types (hri_msgs is not installable here), one stamp per set.

2D stage -> 3D people stage, per camera:

- ``<cam>/people_2d`` (geometry_msgs/PoseArray): header = the set's stamp and the camera's optical
  frame; the people the camera sees, in no particular order, J poses each (person k = poses k*J ..
  k*J+J-1, H36M order): position = (u px, v px, confidence in [0, 1]) in the full image, identity
  orientation; a missed joint has NaN u, v and confidence 0. Zero poses: nobody in view.
- ``<cam>/people_2d/camera_info``: the image camera (same stamp); ``people_2d/sets`` the set report.

3D people stage (REP-155's spirit, one id per body, as far as standard messages allow):

- ``/humans_3d/poses`` (geometry_msgs/PoseArray, frame ``world``, metres): the confirmed people, J
  poses each in H36M order, in the order of ``/humans_3d/ids``; NaN x, y, z = a joint not placed.
  Published for every set (zero poses: nobody).
- ``/humans_3d/ids`` (std_msgs/Int32MultiArray): the track id of each person block; ``layout.dim[0]``
  = ('people', P, P), ``layout.dim[1].label`` = 'stamp_ns=<stamp>' ties it to the PoseArray (the
  message type has no header; the same convention as ``/human_pose_3d/confidence``).
- ``/humans_3d/std`` (std_msgs/Float32MultiArray): each joint's standard deviation (m) from the
  temporal filter, P x J row-major, NaN = unknown; dims ('people', P, P*J), ('joints', J, J), stamp.
- ``/humans_3d/detections`` (std_msgs/Int32MultiArray): the association, which 2D person of each camera
  every published person took: P x C row-major, entry (p, c) = the block index k of camera c's
  ``<cam>/people_2d`` message of the same stamp (poses k*J .. k*J+J-1) that person p of
  ``/humans_3d/ids`` took, -1 = none (not seen there, left out, or that camera missed the set);
  ``layout.dim[0]`` = ('people', P, P*C), ``layout.dim[1]`` = ('cameras=<cam>,<cam>,...', C, C): the
  columns' camera namespaces (people_node's ``cameras``), then the 'stamp_ns=<stamp>' label.
- ``/humans_3d/markers`` (visualization_msgs/MarkerArray): DELETEALL, then per person (namespace
  ``person_<id>``) a SPHERE_LIST of joints and a LINE_LIST of bones in a colour of its id, and a
  TEXT_VIEW_FACING label 'id <id>' above the head.
"""

from __future__ import annotations

import colorsys

import numpy as np
from geometry_msgs.msg import PoseArray
from std_msgs.msg import ColorRGBA, Float32MultiArray, Int32MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from mvpose_ros.core.skeleton import H36M17, Skeleton
from mvpose_ros.errors import MvposeError
from mvpose_ros.io.people_evidence import CAMERAS_LABEL, PEOPLE_DETECTIONS_TOPIC
from mvpose_ros.ros.markers import confidence_stamp_ns, pose_array, pose_array_to_numpy, pose_markers
from mvpose_ros.ros.sync import ns_to_stamp

__all__ = ["PEOPLE_2D_SETS", "people_2d_topics", "people_2d_message", "people_2d_to_numpy", "id_colour",
           "people_markers", "ids_message", "std_message", "detections_message", "PeoplePublishers", "HUMANS_TOPICS"]

PEOPLE_2D_SETS = "people_2d/sets"
HUMANS_TOPICS = {"poses": "/humans_3d/poses", "ids": "/humans_3d/ids", "std": "/humans_3d/std",
                 "detections": PEOPLE_DETECTIONS_TOPIC, "markers": "/humans_3d/markers", "status": "/humans_3d/status"}
_STAMP = "stamp_ns="


def people_2d_topics(camera: str) -> dict[str, str]:
    """Relative topic names of one camera's 2D people: ``people``, ``info``."""
    return {"people": f"{camera}/people_2d", "info": f"{camera}/people_2d/camera_info"}


def people_2d_message(points: np.ndarray, confidence: np.ndarray, stamp, frame_id: str) -> PoseArray:
    """(P, J, 2) image px + (P, J) confidences -> PoseArray of (u, v, confidence) blocks (module docstring)."""
    points = np.asarray(points, dtype=np.float64)
    conf = np.nan_to_num(np.asarray(confidence, dtype=np.float64), nan=0.0)
    missed = ~np.isfinite(points).all(axis=-1)
    conf = np.where(missed, 0.0, np.clip(conf, 0.0, 1.0))
    return pose_array(np.concatenate([points, conf[..., None]], axis=-1).reshape(-1, 3), stamp, frame_id)


def people_2d_to_numpy(msg: PoseArray, topic: str, num_joints: int) -> tuple[np.ndarray, np.ndarray]:
    """PoseArray of ``people_2d_message`` -> ((P, J, 2) px with NaN for missed joints, (P, J) confidences).

    Raises MvposeError naming ``topic`` for a length that is not a multiple of J, a confidence outside
    [0, 1], or an infinite pixel.
    """
    values = pose_array_to_numpy(msg)
    if len(values) % num_joints:
        raise MvposeError(f"{topic}: {len(values)} poses is not a whole number of {num_joints}-joint people")
    values = values.reshape(-1, num_joints, 3)
    conf = values[..., 2]
    if not (np.isfinite(conf) & (conf >= 0.0) & (conf <= 1.0)).all():
        raise MvposeError(f"{topic}: a joint confidence (z) is not in [0, 1]")
    if np.isinf(values[..., :2]).any():
        raise MvposeError(f"{topic}: a keypoint is infinite (a missed joint is NaN)")
    points = values[..., :2].copy()
    missed = ~np.isfinite(points).all(axis=-1) | (conf <= 0.0)
    points[missed] = np.nan
    return points, np.where(missed, 0.0, conf)


def _layout(msg, dims: list[tuple[str, int, int]], stamp_ns: int):
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride) for label, size, stride in dims]
    msg.layout.dim.append(MultiArrayDimension(label=f"{_STAMP}{int(stamp_ns)}", size=1, stride=1))
    return msg


def ids_message(ids: np.ndarray, stamp_ns: int) -> Int32MultiArray:
    """(P,) track ids -> Int32MultiArray with the stamp in its layout."""
    ids = [int(i) for i in np.asarray(ids).ravel()]
    return _layout(Int32MultiArray(data=ids), [("people", len(ids), len(ids))], stamp_ns)


def std_message(std: np.ndarray, stamp_ns: int) -> Float32MultiArray:
    """(P, J) joint std (m, NaN unknown) -> Float32MultiArray with the stamp in its layout."""
    std = np.asarray(std, dtype=np.float64)
    P, J = std.shape
    return _layout(Float32MultiArray(data=[float(v) for v in std.ravel()]),
                   [("people", P, P * J), ("joints", J, J)], stamp_ns)


def detections_message(taken: np.ndarray, cameras: list[str], stamp_ns: int) -> Int32MultiArray:
    """(P, C) detection index per person and camera of ``cameras`` (-1: none) -> Int32MultiArray (module docstring)."""
    taken = np.asarray(taken, dtype=int).reshape(-1, len(cameras))
    P, C = taken.shape
    if any("," in c for c in cameras):
        raise MvposeError(f"camera names {cameras} hold a ',' (the column label separates them with it)")
    return _layout(Int32MultiArray(data=[int(v) for v in taken.ravel()]),
                   [("people", P, P * C), (CAMERAS_LABEL + ",".join(cameras), C, C)], stamp_ns)


def multiarray_stamp_ns(msg) -> int | None:
    """The stamp a ``/humans_3d/ids`` or ``/humans_3d/std`` message carries in its layout."""
    return confidence_stamp_ns(msg)


def id_colour(track: int) -> ColorRGBA:
    """A colour per id: hues a golden-ratio step apart, so neighbouring ids differ."""
    r, g, b = colorsys.hsv_to_rgb((0.618034 * (int(track) + 1)) % 1.0, 0.85, 0.95)
    return ColorRGBA(r=r, g=g, b=b, a=1.0)


def people_markers(ids: np.ndarray, joints: np.ndarray, stamp, frame_id: str = "world",
                   skeleton: Skeleton = H36M17) -> MarkerArray:
    """Markers of the people (module docstring): one namespace per id, joints and bones in its colour, a label."""
    clear = Marker(action=Marker.DELETEALL)
    clear.header.stamp, clear.header.frame_id = stamp, frame_id
    out = [clear]
    head = skeleton.index("head") if "head" in skeleton.joint_names else 0
    for track, pose in zip(np.asarray(ids).tolist(), np.asarray(joints, dtype=np.float64)):
        colour, ns = id_colour(track), f"person_{track}"
        body = pose_markers(pose, None, stamp, frame_id, skeleton).markers[1:]  # spheres, bones
        for marker in body:
            marker.ns = ns
            marker.color = colour
            marker.colors = [colour] * len(marker.colors)
        top = pose[head] if np.isfinite(pose[head]).all() else np.nanmean(pose, axis=0)
        if not np.isfinite(top).all():
            continue
        label = Marker(type=Marker.TEXT_VIEW_FACING, id=2, action=Marker.ADD, ns=ns, text=f"id {track}")
        label.header = body[0].header
        label.pose.position.x, label.pose.position.y, label.pose.position.z = (float(top[0]), float(top[1]),
                                                                               float(top[2]) + 0.25)
        label.pose.orientation.w = 1.0
        label.scale.z, label.color, label.lifetime = 0.2, colour, body[0].lifetime
        out += body + [label]
    return MarkerArray(markers=out)


class PeoplePublishers:
    """The 3D people stage's outputs on ``/humans_3d/*``, all with the set's stamp (markers only while watched)."""

    def __init__(self, node, frame_id: str, qos) -> None:
        self.frame_id = frame_id
        self.poses = node.create_publisher(PoseArray, HUMANS_TOPICS["poses"], qos)
        self.ids = node.create_publisher(Int32MultiArray, HUMANS_TOPICS["ids"], qos)
        self.std = node.create_publisher(Float32MultiArray, HUMANS_TOPICS["std"], qos)
        self.detections = node.create_publisher(Int32MultiArray, HUMANS_TOPICS["detections"], qos)
        self.markers = node.create_publisher(MarkerArray, HUMANS_TOPICS["markers"], qos)

    def publish(self, ids: np.ndarray, joints: np.ndarray, std: np.ndarray, stamp_ns: int,
                taken: np.ndarray, cameras: list[str]) -> None:
        """(P,) ids, (P, J, 3) m, (P, J) m and (P, C) detections taken per camera of ``cameras`` of one set."""
        stamp = ns_to_stamp(stamp_ns)
        joints = np.asarray(joints, dtype=np.float64)
        self.detections.publish(detections_message(taken, cameras, stamp_ns))
        self.ids.publish(ids_message(ids, stamp_ns))
        self.std.publish(std_message(np.asarray(std).reshape(joints.shape[:2]), stamp_ns))
        self.poses.publish(pose_array(joints.reshape(-1, 3), stamp, self.frame_id))
        if self.markers.get_subscription_count():
            self.markers.publish(people_markers(ids, joints, stamp, self.frame_id))
